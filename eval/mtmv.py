"""python -m eval.mtmv --ckpt CKPT — multi-task multi-variation evaluation on a CPU.

CKPT is a PolarNet checkpoint, ``expert`` (the scripted expert's waypoints as poses and gripper states,
through exactly the path a checkpoint's actions take: the ceiling), ``expert-scripted`` (the expert
with its per-waypoint straight-line/collision flags, as demo_gen runs it) or ``noop`` (the floor).
``--collisions check`` (default) plans with coal collision checks as RLBench's ``ignore_collisions=False``
branch; ``--collisions ignore`` is PolarNet's published protocol. Each task runs ``--episodes`` episodes with
seeds ``--seed + i``; each episode's variation is drawn from its seed over all variations. Test seeds
start at 1,000,000 by default, disjoint from demo_gen's (0 upward, a few hundred per task).
Results are appended to OUT/results.jsonl as episodes finish (an interrupted run resumes); an episode
whose worker process dies twice (a simulator crash, an out-of-memory kill) is a failure with reason
``worker_crashed``. The report is OUT/report.json, report.md and report.png.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

TEST_SEED_START = 1_000_000
ALL_CAMERAS = ("left_shoulder", "right_shoulder", "wrist", "front")


class EvalError(RuntimeError):
    """Bad input; printed as one line."""


# ----- worker side --------------------------------------------------------------------------------
_CACHE: dict = {}


def _env(task: str, video: bool):
    key = ("env", task, video)
    if key not in _CACHE:
        import task_defs

        env = task_defs.make(task)
        if video:
            from eval.video import FrameRecorder

            env = FrameRecorder(env)
        _CACHE[key] = env
    return _CACHE[key]


def _agent(spec: str, cameras, threads: int):
    key = ("agent", spec, cameras)
    if key not in _CACHE:
        import torch

        from eval.agents import make_agent

        torch.set_num_threads(threads)  # workers share the cores: oversubscribed BLAS threads crawl
        _CACHE[key] = make_agent(spec, cameras)
    return _CACHE[key]


def evaluate_one(spec: str, task: str, index: int, seed: int, cfg: dict, cameras: list | None,
                 video_dir: str | None, threads: int = 1) -> dict:
    """Run one episode in this worker. ``cameras``: the --cameras override, or None (the agent's own)."""
    from eval.harness import EpisodeConfig, run_episode

    try:
        env = _env(task, video_dir is not None)
        agent = _agent(spec, tuple(cameras) if cameras else None, threads)
        used = tuple(cameras) if cameras else getattr(agent, "cameras", ALL_CAMERAS)
        row = run_episode(env, agent, task, seed, EpisodeConfig(**cfg, cameras=used))
        if video_dir is not None:
            env.write(Path(video_dir) / f"{task}_{index:03d}.mp4")
    except Exception as exc:  # noqa: BLE001 - one crashing episode is a recorded failure, not a dead run
        return failed_row(task, index, seed, f"error:{type(exc).__name__}: {exc}")
    return dict(row, index=index)


def failed_row(task: str, index: int, seed: int, reason: str) -> dict:
    """The result row of an episode that ended without an outcome (an exception, a dead worker): a failure
    with ``reason``, nothing measured, the keys of every other row."""
    return dict(task=task, seed=seed, variation=None, instruction=None, success=False, reason=reason, keysteps=0,
                collision_retries=0, move_retries=0, linear_fallbacks=0, moves={}, wall_s=0.0,
                time_s=dict(policy=0.0, planning=0.0, simulation=0.0, rendering=0.0), index=index)


# ----- orchestration --------------------------------------------------------------------------------
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m eval.mtmv", description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True, help="PolarNet checkpoint, 'expert', 'expert-scripted' or 'noop'")
    p.add_argument("--collisions", choices=("check", "ignore"), default="check",
                   help="check: coal-checked plans, once more unchecked if none (default); ignore: PolarNet's protocol")
    p.add_argument("--tasks", default="all", help="comma-separated task names or 'all'")
    p.add_argument("--episodes", type=int, default=25, help="episodes per task (default 25)")
    p.add_argument("--seed", type=int, default=TEST_SEED_START, help=f"first test seed (default {TEST_SEED_START})")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel workers (default: all cores)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/eval/<ckpt name>)")
    p.add_argument("--max-steps", type=int, default=25, help="keysteps per episode (default 25)")
    p.add_argument("--max-tries", type=int, default=10, help="move attempts per step while > 5 cm off (default 10)")
    p.add_argument("--cameras", default=None, help=f"camera subset, comma-separated from {','.join(ALL_CAMERAS)}")
    p.add_argument("--camera-perturb", type=float, default=0.0, help="perturbation factor F: +-F cm, +-5F deg")
    p.add_argument("--instruction", choices=("random", "first"), default="random",
                   help="a random paraphrase per episode (PolarNet) or the first template (PerAct)")
    p.add_argument("--video", action="store_true", help="write an mp4 per episode under OUT/videos")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--ray-address", default=None, help="a running Ray cluster (with --backend ray)")
    return p.parse_args(argv)


def _validate(args) -> tuple[list[str], list[str] | None, Path]:
    import task_defs

    tasks = task_defs.select(args.tasks)
    if args.episodes < 1 or args.workers < 1 or args.max_steps < 1 or args.max_tries < 1:
        raise EvalError("--episodes, --workers, --max-steps and --max-tries must be >= 1")
    cameras = None
    if args.cameras:
        cameras = [c.strip() for c in args.cameras.split(",") if c.strip()]
        unknown = sorted(set(cameras) - set(ALL_CAMERAS))
        if unknown or not cameras:
            raise EvalError(f"--cameras {args.cameras!r}: choose from {', '.join(ALL_CAMERAS)}")
    from eval.agents import BUILTIN_AGENTS

    if args.ckpt not in BUILTIN_AGENTS:
        from polarnet_ms.checkpoint import CheckpointError, load_checkpoint

        try:
            ckpt = load_checkpoint(args.ckpt)
        except CheckpointError as exc:
            raise EvalError(str(exc)) from None
        missing = sorted(set(ckpt["tasks"]) - set(task_defs.TASKS))
        if len(set(ckpt["tasks"])) > 1 and missing:
            raise EvalError(f"checkpoint {args.ckpt} knows tasks this suite lacks: {', '.join(missing)}")
    name = args.ckpt if args.ckpt in BUILTIN_AGENTS else "-".join(filter(None, [Path(args.ckpt).parent.name, Path(args.ckpt).stem]))
    out = args.out or Path("runs/eval") / f"{name}-{args.collisions}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise EvalError(f"cannot write to {out} ({exc.strerror}); choose another --out") from None
    return tasks, cameras, out


def run(args) -> dict:
    from tqdm import tqdm

    from eval.harness import EpisodeConfig
    from eval.report import markdown, write_report
    from polarnet_ms.jsonlog import append_row, read_rows, write_json
    from polarnet_ms.parallel import WORKER_CRASHED, WorkerPool
    from polarnet_ms.provenance import provenance

    tasks, cameras, out = _validate(args)
    cfg = dict(max_steps=args.max_steps, max_tries=args.max_tries, camera_perturb=args.camera_perturb,
               instruction=args.instruction, collisions=args.collisions)
    settings = dict(agent=args.ckpt, seed=args.seed, cameras=cameras, **cfg)
    config_path = out / "config.json"
    if config_path.exists():
        previous = json.loads(config_path.read_text())
        if previous != settings:
            changed = sorted(k for k in settings if previous.get(k) != settings[k])
            raise EvalError(f"{out} holds an evaluation with other settings ({', '.join(changed)}); use another --out")
    else:
        write_json(config_path, settings)
    results = out / "results.jsonl"
    rows = read_rows(results)
    done = {(r["task"], r["index"]) for r in rows}
    pending = [(t, i) for t in tasks for i in range(args.episodes) if (t, i) not in done]
    threads = max(1, (os.cpu_count() or 1) // args.workers)
    video_dir = None
    if args.video:
        video_dir = str(out / "videos")
        Path(video_dir).mkdir(exist_ok=True)
    start = time.perf_counter()
    bar = tqdm(total=len(tasks) * args.episodes, initial=len(tasks) * args.episodes - len(pending), unit="episode",
               desc="eval", dynamic_ncols=True)
    jobs = ((args.ckpt, task, index, args.seed + index, cfg, cameras, video_dir, threads) for task, index in pending)
    with WorkerPool(args.backend, args.workers, args.ray_address) as pool, results.open("a") as log:
        for (_, task, index, seed, *_), row in pool.run(evaluate_one, lambda _: next(jobs, None)):
            if row is WORKER_CRASHED:
                row = failed_row(task, index, seed, WORKER_CRASHED)
            rows.append(row)
            append_row(log, row)
            bar.update(1)
            mine = [r for r in rows if r["task"] == row["task"]]
            bar.set_postfix(task=row["task"], success=f"{sum(r['success'] for r in mine)}/{len(mine)}")
    bar.close()
    order = {t: k for k, t in enumerate(tasks)}
    rows = sorted((r for r in rows if r["task"] in order and r["index"] < args.episodes),
                  key=lambda r: (order[r["task"]], r["index"]))
    meta = dict(config=dict(settings, tasks=tasks, episodes=args.episodes, workers=args.workers, backend=args.backend,
                            episode=asdict(EpisodeConfig(**cfg))),
                wall_s_this_run=time.perf_counter() - start, provenance=provenance())
    report = write_report(out, rows, tasks, meta)
    print(markdown(report, f"{args.ckpt}: {report['episodes']} episodes"))
    print(f"report: {out / 'report.json'}, {out / 'report.md'}, {out / 'report.png'}")
    return report


def main(argv=None) -> int:
    args = parse_args(argv)
    import task_defs
    from polarnet_ms.cli import run_command
    from polarnet_ms.sim.render import RendererError, check_renderer

    def evaluate() -> None:
        check_renderer()
        run(args)

    return run_command(evaluate, (EvalError, RendererError, task_defs.UnknownTaskError),
                       "finished episodes are kept; run the same command again to resume")


if __name__ == "__main__":
    sys.exit(main())
