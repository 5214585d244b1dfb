"""The main job: a trained PolarNet that works, then demos -> PolarNet -> evaluation, end to end, on a CPU.

  .venv/bin/python scripts/pipeline.py [--out runs/pipeline] [--ckpt checkpoints/multitask3.pt] [--shipped-only]

1. the shipped checkpoint (``--ckpt``, default checkpoints/multitask3.pt), the expert (ceiling) and noop
   (floor) on a few test episodes of each task the checkpoint was trained on (``python -m eval.mtmv``),
   side by side (``python -m eval.compare``); ``--ckpt none`` leaves this step out, ``--shipped-only``
   runs it alone (``make demo-shipped``);
2. ``python -m demo_gen``: a few expert demos per task (``--tasks``);
3. ``python -m polarnet_ms.train``: a small multi-task PolarNet, briefly (it will not be good: this
   shows the pipeline working, not a result);
4. ``python -m eval.mtmv``: the expert, noop and the small checkpoint, each on a few test episodes per
   task; prints the tables and writes report.png per agent. Step 1's table is printed again at the end.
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
    p.add_argument("--shipped-only", action="store_true", help="step 4 only (no demos, no training)")
    args = p.parse_args()
    shipped_tasks = None if args.ckpt == "none" else checkpoint_tasks(args.ckpt)
    if args.shipped_only and not shipped_tasks:
        sys.exit("error: --shipped-only needs a checkpoint (--ckpt), not 'none'")
    start = time.perf_counter()
    shipped = args.out / "shipped"
    runs = (shipped_checkpoint(args.ckpt, shipped_tasks, args.ckpt_episodes, args.workers, shipped)
            if shipped_tasks else [])
    if args.shipped_only:
        print(f"\nfinished in {time.perf_counter() - start:.0f} s; reports under {shipped}")
        return
    small_pipeline(args)
    if runs:
        comparison(args.ckpt, args.ckpt_episodes, runs)
    print(f"\npipeline finished in {time.perf_counter() - start:.0f} s; reports under {args.out / 'eval'}"
          + (f" and {shipped}" if runs else ""))


def small_pipeline(args) -> None:
    """Steps 2-4: demos, a briefly trained PolarNet, its evaluation beside expert and noop."""
    tasks = args.tasks.split(",")
    demos, run_dir = args.out / "demos", args.out / "polarnet"
    step("2/4 demonstrations", "demo_gen", "--task", args.tasks, "--episodes", args.demos, "--out", demos,
         "--workers", args.workers)
    ckpt = run_dir / "last.pt"
    if not ckpt.exists():
        step("3/4 training", "polarnet_ms.train", "--datasets", *[demos / t for t in tasks], "--out", run_dir,
             "--width", 32, "--npoints", 1024, "--batch-episodes", 4, "--num-steps", args.train_steps,
             "--warmup-steps", max(1, args.train_steps // 10), "--save-every", args.train_steps, "--log-every", 5,
             "--lr", "1e-3")
    for agent in ("expert", "noop", ckpt):
        name = agent if isinstance(agent, str) else "polarnet"
        step(f"4/4 evaluation ({name})", "eval.mtmv", "--ckpt", agent, "--tasks", args.tasks,
             "--episodes", args.episodes, "--workers", args.workers, "--out", args.out / "eval" / name)


def shipped_checkpoint(ckpt: str, tasks: list[str], episodes: int, workers: int, out: Path) -> list[tuple[Path, str]]:
    """Step 1: ``ckpt``, the expert and noop on ``episodes`` test episodes of each of ``tasks``, each into
    OUT/<label>, then the three side by side; returns [(run directory, label)]."""
    runs = []
    for agent in (ckpt, "expert", "noop"):
        label = Path(ckpt).stem if agent == ckpt else agent
        step(f"1/4 shipped checkpoint ({label})", "eval.mtmv", "--ckpt", agent, "--tasks", ",".join(tasks),
             "--episodes", episodes, "--workers", workers, "--out", out / label)
        runs.append((out / label, label))
    comparison(ckpt, episodes, runs)
    return runs


def comparison(ckpt: str, episodes: int, runs: list[tuple[Path, str]]) -> None:
    """Print the runs side by side (python -m eval.compare)."""
    print(f"\n=== {ckpt} beside the expert (ceiling) and noop (floor), {episodes} test episodes per task "
          f"(seeds from 1,000,000; docs/RESULTS.md has 25 per task)", flush=True)
    subprocess.run([sys.executable, "-m", "eval.compare", *[str(r) for r, _ in runs],
                    *[x for _, label in runs for x in ("--label", label)]], check=True)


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
