"""Benchmark and expert measurement for demo generation. Prints figures; writes nothing by default.

  .venv/bin/python scripts/bench_demo_gen.py --seeds 100            # per task: success, failure kinds, timings
  .venv/bin/python scripts/bench_demo_gen.py --cli-demos 100        # also: wall time of python -m demo_gen, 2 workers

Per task (one process, one env): expert success rate over --seeds seeds and failures by reason;
demos/s per worker; 4-camera keystep capture ms (median, p90); planning ms per keystep move; peak RSS.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np


def measure_task(task: str, seeds: range) -> dict:
    import gymnasium as gym

    import task_defs
    from demo_gen.episode_runner import run_demo
    from demo_gen.recorder import TrajectoryRecorder

    env = TrajectoryRecorder(gym.make(task_defs.env_id(task), obs_mode="state", sim_backend="physx_cpu"))
    run_demo(env, task, seeds[0] - 1, None)  # warm-up: the first capture in a process compiles shaders
    results, start = [], time.perf_counter()
    for seed in seeds:
        results.append(run_demo(env, task, seed, None))
    wall = time.perf_counter() - start
    ok = [r for r in results if r.success]
    capture = np.array([ms for r in ok for ms in r.stats["capture_ms"]])
    planning = np.array([r.stats["planning_ms"] / r.stats["waypoints"] for r in ok])
    checks = [r.stats["keystep_check"] for r in ok]
    env.close()
    return dict(
        task=task, seeds=f"{seeds[0]}..{seeds[-1]}", success_rate=len(ok) / len(results),
        failures=dict(Counter(r.reason for r in results if not r.success)),
        failed_seeds={r.seed: r.reason for r in results if not r.success},
        demos_per_s_per_worker=len(results) / wall,
        capture_4cam_ms=dict(median=float(np.median(capture)), p90=float(np.percentile(capture, 90))),
        planning_ms_per_keystep=dict(median=float(np.median(planning)), p90=float(np.percentile(planning, 90))),
        keysteps_per_demo=float(np.mean([r.stats["keysteps"] for r in ok])),
        keystep_check=dict(waypoints=sum(c["waypoints"] for c in checks), matched=sum(c["matched"] for c in checks),
                           extra_keysteps=sum(c["extra_keysteps"] for c in checks)),
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )


def measure_cli(task: str, demos: int, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "demo_gen", "--task", task, "--episodes", str(demos),
                              "--out", out, "--workers", str(workers)], capture_output=True, text=True)
        wall = time.perf_counter() - start
        summary = json.loads((Path(out) / task / "summary.json").read_text()) if run.returncode == 0 else {}
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return dict(task=task, demos=demos, workers=workers, wall_s=wall, returncode=run.returncode,
                attempts=summary.get("attempts"), peak_worker_rss_mb=children)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="open_drawer,push_buttons")
    p.add_argument("--seeds", type=int, default=20, help="seeds per task (from --seed-start)")
    p.add_argument("--seed-start", type=int, default=10_000)
    p.add_argument("--cli-demos", type=int, default=0, help="also time python -m demo_gen for this many demos")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    from polarnet_ms.provenance import provenance

    print(json.dumps(dict(provenance=provenance()), indent=1))
    for task in args.tasks.split(","):
        print(json.dumps(measure_task(task, range(args.seed_start, args.seed_start + args.seeds)), indent=1))
        if args.cli_demos:
            print(json.dumps(measure_cli(task, args.cli_demos, args.workers), indent=1))


if __name__ == "__main__":
    main()
