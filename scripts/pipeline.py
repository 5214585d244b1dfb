"""The main job at small scale: demos -> PolarNet -> evaluation, end to end, on a CPU.

  .venv/bin/python scripts/pipeline.py [--out runs/pipeline] [--tasks open_drawer,push_buttons]

1. ``python -m demo_gen``: a few expert demos per task;
2. ``python -m polarnet_ms.train``: a small multi-task PolarNet, briefly (it will not be good: this
   shows the pipeline working, not a result);
3. ``python -m eval.mtmv``: the expert (upper bound), noop (floor) and the trained checkpoint, each on
   a few test episodes per task; prints the tables and writes report.png per agent;
4. the shipped checkpoint (``--ckpt``, default checkpoints/multitask3.pt), the expert and noop on a few
   test episodes of each task the checkpoint was trained on, then ``python -m eval.compare``: a trained
   PolarNet that works, beside its ceiling and floor (``--ckpt none`` leaves this step out).
Every step is the same command a user runs, so a finished step is skipped when the job is rerun.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path


def step(title: str, module: str, *args) -> None:
    print(f"\n=== {title}: python -m {module} {' '.join(map(str, args))}", flush=True)
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", module, *map(str, args)])
    if run.returncode != 0:
        sys.exit(f"pipeline stopped: {module} exited with {run.returncode}")
    print(f"=== {title} done in {time.perf_counter() - start:.0f} s", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/pipeline"))
    p.add_argument("--tasks", default="open_drawer,push_buttons")
    p.add_argument("--demos", type=int, default=10, help="demos per task")
    p.add_argument("--train-steps", type=int, default=60)
    p.add_argument("--episodes", type=int, default=6, help="evaluation episodes per task and agent")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ckpt", default="checkpoints/multitask3.pt",
                   help="shipped checkpoint for step 4, or 'none' (default checkpoints/multitask3.pt)")
    p.add_argument("--ckpt-episodes", type=int, default=3, help="step 4: test episodes per task and agent")
    args = p.parse_args()
    shipped_tasks = None if args.ckpt == "none" else checkpoint_tasks(args.ckpt)
    tasks = args.tasks.split(",")
    demos, run_dir = args.out / "demos", args.out / "polarnet"
    start = time.perf_counter()
    step("1/4 demonstrations", "demo_gen", "--task", args.tasks, "--episodes", args.demos, "--out", demos,
         "--workers", args.workers)
    ckpt = run_dir / "last.pt"
    if not ckpt.exists():
        step("2/4 training", "polarnet_ms.train", "--datasets", *[demos / t for t in tasks], "--out", run_dir,
             "--width", 32, "--npoints", 1024, "--batch-episodes", 4, "--num-steps", args.train_steps,
             "--warmup-steps", max(1, args.train_steps // 10), "--save-every", args.train_steps, "--log-every", 5,
             "--lr", "1e-3")
    for agent in ("expert", "noop", ckpt):
        name = agent if isinstance(agent, str) else "polarnet"
        step(f"3/4 evaluation ({name})", "eval.mtmv", "--ckpt", agent, "--tasks", args.tasks,
             "--episodes", args.episodes, "--workers", args.workers, "--out", args.out / "eval" / name)
    if shipped_tasks:
        shipped = args.out / "shipped"
        name = Path(args.ckpt).stem
        runs = []
        for agent in (args.ckpt, "expert", "noop"):
            label = name if agent == args.ckpt else agent
            step(f"4/4 shipped checkpoint ({label})", "eval.mtmv", "--ckpt", agent, "--tasks", ",".join(shipped_tasks),
                 "--episodes", args.ckpt_episodes, "--workers", args.workers, "--out", shipped / label)
            runs.append((shipped / label, label))
        print(f"\n=== {args.ckpt} beside the expert (ceiling) and noop (floor), {args.ckpt_episodes} test episodes "
              f"per task (seeds from 1,000,000; docs/RESULTS.md has 25 per task)", flush=True)
        subprocess.run([sys.executable, "-m", "eval.compare", *[str(r) for r, _ in runs],
                        *[x for _, label in runs for x in ("--label", label)]], check=True)
    print(f"\npipeline finished in {time.perf_counter() - start:.0f} s; reports under {args.out / 'eval'}"
          + (f" and {args.out / 'shipped'}" if shipped_tasks else ""))


def checkpoint_tasks(path: str) -> list[str]:
    """The tasks a checkpoint was trained on; a missing or unreadable file ends the job in one line."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, as `python -m` finds it
    from polarnet_ms.checkpoint import CheckpointError, load_checkpoint

    try:
        return list(load_checkpoint(path)["tasks"])
    except CheckpointError as exc:
        sys.exit(f"error: {exc}; pass --ckpt another checkpoint, or --ckpt none")


if __name__ == "__main__":
    main()
