"""python -m demo_gen — generate keystep demonstration datasets with the scripted experts.

Example: python -m demo_gen --task open_drawer,push_buttons --episodes 100 --out data/demos --workers 2
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m demo_gen", description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, help="task name, comma-separated names, or 'all'")
    p.add_argument("--episodes", type=int, default=100, help="successful demos to keep per task (default 100)")
    p.add_argument("--seed-start", type=int, default=0, help="first episode seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("data/demos"), help="output directory (default data/demos)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="parallel worker processes (default: all cores)")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="local worker processes, or Ray tasks (a local Ray instance unless --ray-address)")
    p.add_argument("--ray-address", default=None, help="address of a running Ray cluster (with --backend ray)")
    p.add_argument("--variation", default="all",
                   help="variation index, or 'all' to draw each episode's variation from its seed (default)")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    import task_defs
    from demo_gen.generate import GenerationError
    from polarnet_ms.cli import run_command
    from polarnet_ms.sim.render import RendererError

    return run_command(lambda: generate(args), (GenerationError, RendererError, task_defs.UnknownTaskError),
                       "finished demos are kept; run the same command again to resume")


def generate(args) -> None:
    import task_defs
    from demo_gen.generate import GenerationError, TaskJob, run_task, summary_line
    from polarnet_ms.parallel import WorkerPool
    from polarnet_ms.sim.render import check_renderer

    names = task_defs.select(args.task)
    if args.episodes < 1 or args.workers < 1 or args.seed_start < 0:
        raise GenerationError("--episodes and --workers must be >= 1 and --seed-start >= 0")
    variation = None
    if args.variation != "all":
        if not args.variation.lstrip("-").isdigit():
            raise GenerationError(f"--variation {args.variation!r}: give an index or 'all'")
        variation = int(args.variation)
        for name in names:
            count = task_defs.variation_count(name)
            if not 0 <= variation < count:
                raise GenerationError(f"--variation {variation} out of range for {name} (0..{count - 1})")
    check_renderer()
    jobs = [TaskJob(n, args.episodes, args.seed_start, variation, args.out / n) for n in names]
    with WorkerPool(args.backend, args.workers, args.ray_address) as pool:
        for job in jobs:
            summary = run_task(job, pool)
            print(summary_line(summary))


if __name__ == "__main__":
    sys.exit(main())
