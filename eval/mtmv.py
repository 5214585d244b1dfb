"""python -m eval.mtmv --ckpt CKPT — multi-task multi-variation evaluation on a CPU.

CKPT is a PolarNet checkpoint, ``expert`` (the scripted expert's waypoints as poses and gripper states,
through exactly the path a checkpoint's actions take: the ceiling), ``expert-scripted`` (the expert
with its per-waypoint straight-line/collision flags, as demo_gen runs it), ``noop`` (the floor) or
``package.module:factory``, a policy of your own (imported, ``factory()`` called; docs/POLICIES.md).
``--collisions check`` (default) plans with coal collision checks as RLBench's ``ignore_collisions=False``
branch; ``--collisions ignore`` is PolarNet's published protocol. Each task runs ``--episodes`` episodes with
seeds ``--seed + i``; each episode's variation is drawn from its seed over all variations. Test seeds
start at 1,000,000 by default, disjoint from demo_gen's (0 upward, a few hundred per task).
Results are appended to OUT/results.jsonl as episodes finish (an interrupted run resumes; a resumed run
refuses other settings, another execution version or a checkpoint file whose contents changed); an
episode whose worker process dies twice (a simulator crash, an out-of-memory kill) is a failure with
reason ``worker_crashed``. An episode that raises is no outcome: its row has reason ``error``, its
traceback is kept in OUT/errors/<task>-<seed>.txt, it counts in no success rate, a resumed run runs it
again, and the run exits with status 2 while any remain (``--allow-errors``: 0). The report is
OUT/report.json, report.md and report.png; it names the collision mode and counts flagged moves.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
import traceback
from dataclasses import asdict
from pathlib import Path

from polarnet_ms.cli import check_output_dir, run_command
from polarnet_ms.data.episode import CAMERAS as ALL_CAMERAS

TEST_SEED_START = 1_000_000


class EvalError(RuntimeError):
    """Bad input; printed as one line."""


# ----- worker side --------------------------------------------------------------------------------
_CACHE: dict = {}
INFERENCE_THREADS = 1   # torch threads per worker (see _agent)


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


def _agent(spec: str, cameras):
    key = ("agent", spec, cameras)
    if key not in _CACHE:
        import torch

        from eval.agents import make_agent

        # One thread per worker, whatever --workers and the core count: a forward pass's float sums depend
        # on how many threads split them, and a policy's episode on those last bits (turn_tap_probe.pt's test
        # seed 1,000,024 succeeds with 2 threads and runs out of keysteps with 1), so the table would depend
        # on the machine's cores. (Oversubscribed BLAS threads would also crawl beside the other workers.)
        torch.set_num_threads(INFERENCE_THREADS)
        _CACHE[key] = make_agent(spec, cameras)
    return _CACHE[key]


def evaluate_one(spec: str, task: str, index: int, seed: int, cfg: dict, cameras: list | None,
                 video_dir: str | None) -> dict:
    """Run one episode in this worker. ``cameras``: the --cameras override, or None (the agent's own)."""
    from eval.harness import EpisodeConfig, run_episode
    from eval.report import ERROR

    try:
        env = _env(task, video_dir is not None)
        agent = _agent(spec, tuple(cameras) if cameras else None)
        used = tuple(cameras) if cameras else getattr(agent, "cameras", ALL_CAMERAS)
        row = run_episode(env, agent, task, seed, EpisodeConfig(**cfg, cameras=used))
        if video_dir is not None:
            env.write(Path(video_dir) / f"{task}_{index:03d}.mp4")
    except Exception as exc:  # noqa: BLE001 - one crashing episode is recorded (as no outcome), not a dead run
        return dict(failed_row(task, index, seed, ERROR), error=f"{type(exc).__name__}: {exc}",
                    traceback=traceback.format_exc())
    return dict(row, index=index)


def failed_row(task: str, index: int, seed: int, reason: str) -> dict:
    """The result row of an episode that ended without an outcome (an exception, a dead worker): reason
    ``reason``, nothing measured, the keys of every other row."""
    from eval.harness import EpisodeResult

    return dict(EpisodeResult(task, seed, reason=reason).row(), index=index)


def keep_traceback(out: Path, row: dict) -> dict:
    """Write an error row's traceback to OUT/errors/<task>-<seed>.txt; return the row without it."""
    text = row.pop("traceback", None)
    if text is not None:
        from polarnet_ms.jsonlog import write_text

        (out / "errors").mkdir(exist_ok=True)
        write_text(out / "errors" / f"{row['task']}-{row['seed']}.txt", text)
    return row


# ----- orchestration --------------------------------------------------------------------------------
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m eval.mtmv", description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True,
                   help="PolarNet checkpoint, 'expert', 'expert-scripted', 'noop' or package.module:factory "
                        "(your own policy: docs/POLICIES.md)")
    p.add_argument("--collisions", choices=("check", "ignore"), default="check",
                   help="check: coal-checked plans, once more unchecked if none (default); ignore: PolarNet's protocol")
    p.add_argument("--tasks", default="all", help="comma-separated task names or 'all'")
    p.add_argument("--episodes", type=int, default=25, help="episodes per task (default 25)")
    p.add_argument("--seed", type=int, default=TEST_SEED_START, help=f"first test seed (default {TEST_SEED_START})")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel workers (default: all cores)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default runs/eval/NAME-COLLISIONS: NAME is the agent, module-factory, "
                        "or the checkpoint's folder and file stem, e.g. runs/eval/checkpoints-open_drawer-check)")
    p.add_argument("--max-steps", type=int, default=25, help="keysteps per episode (default 25)")
    p.add_argument("--max-tries", type=int, default=10, help="move attempts per step while > 5 cm off (default 10)")
    p.add_argument("--cameras", default=None, help=f"camera subset, comma-separated from {','.join(ALL_CAMERAS)}")
    p.add_argument("--camera-perturb", type=float, default=0.0, help="perturbation factor F: +-F cm, +-5F deg")
    p.add_argument("--instruction", choices=("random", "first"), default="random",
                   help="a random paraphrase per episode (PolarNet) or the first template (PerAct)")
    p.add_argument("--video", action="store_true", help="write an mp4 per episode under OUT/videos")
    p.add_argument("--backend", choices=("process", "ray"), default="process")
    p.add_argument("--ray-address", default=None, help="a running Ray cluster (with --backend ray)")
    p.add_argument("--allow-errors", action="store_true",
                   help="exit 0 even when episodes raised (they are left out of the report either way)")
    return p.parse_args(argv)


def file_sha256(path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_resume(out: Path, settings: dict) -> None:
    """Refuse (EvalError, one line) to resume ``out`` when its config.json holds other settings; write
    the settings when it holds none."""
    from polarnet_ms.jsonlog import write_json

    config_path = out / "config.json"
    if not config_path.exists():
        write_json(config_path, settings)
        return
    previous = json.loads(config_path.read_text())
    if previous == settings:
        return
    changed = sorted(k for k in set(settings) | set(previous) if previous.get(k) != settings.get(k))
    if changed == ["checkpoint_sha256"] and previous.get("checkpoint_sha256"):
        raise EvalError(f"{out} evaluated {settings['agent']} when its contents were different (sha256 "
                        f"{previous['checkpoint_sha256'][:12]}…, now {settings['checkpoint_sha256'][:12]}…); "
                        f"use another --out")
    raise EvalError(f"{out} holds an evaluation with other settings ({', '.join(changed)}); use another --out")


def agent_name(spec: str) -> str:
    """The default output directory's stem: a built-in agent's name, ``module-factory`` for a policy of
    one's own, else the checkpoint's folder and file stem (checkpoints/open_drawer.pt -> checkpoints-open_drawer)."""
    from eval.agents import BUILTIN_AGENTS
    from eval.user_policy import is_policy_spec

    if spec in BUILTIN_AGENTS:
        return spec
    if is_policy_spec(spec):
        return spec.replace(":", "-")
    return "-".join(filter(None, [Path(spec).parent.name, Path(spec).stem]))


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
    from eval.user_policy import PolicySpecError, is_policy_spec, load_policy

    if is_policy_spec(args.ckpt):
        try:
            load_policy(args.ckpt)  # here first, so a bad module or factory is one line, not an error per episode
        except PolicySpecError as exc:
            raise EvalError(str(exc)) from None
    elif args.ckpt not in BUILTIN_AGENTS:
        from polarnet_ms.checkpoint import CheckpointError, load_checkpoint

        try:
            ckpt = load_checkpoint(args.ckpt)
        except CheckpointError as exc:
            hint = "" if Path(args.ckpt).exists() else (
                f"; --ckpt takes a checkpoint file, {', '.join(BUILTIN_AGENTS)} or package.module:factory "
                f"(docs/POLICIES.md)")
            raise EvalError(f"{exc}{hint}") from None
        missing = sorted(set(ckpt["tasks"]) - set(task_defs.TASKS))
        if len(set(ckpt["tasks"])) > 1 and missing:
            raise EvalError(f"checkpoint {args.ckpt} knows tasks this suite lacks: {', '.join(missing)}")
    out = args.out or Path("runs/eval") / f"{agent_name(args.ckpt)}-{args.collisions}"
    check_output_dir(out, EvalError)
    return tasks, cameras, out


def run(args) -> dict:
    from tqdm import tqdm

    from eval.agents import BUILTIN_AGENTS
    from eval.harness import EXECUTION_VERSION, EpisodeConfig
    from eval.report import ERROR, markdown, title, write_report
    from polarnet_ms.jsonlog import append_row, read_rows
    from polarnet_ms.parallel import WORKER_CRASHED, WorkerPool
    from polarnet_ms.provenance import provenance

    tasks, cameras, out = _validate(args)
    cfg = dict(max_steps=args.max_steps, max_tries=args.max_tries, camera_perturb=args.camera_perturb,
               instruction=args.instruction, collisions=args.collisions)
    from eval.user_policy import is_policy_spec, source_sha256

    if args.ckpt in BUILTIN_AGENTS:
        sha = None
    else:  # a policy of one's own: its module's source, so a resumed run notices an edited policy
        sha = source_sha256(args.ckpt) if is_policy_spec(args.ckpt) else file_sha256(args.ckpt)
    settings = dict(agent=args.ckpt, seed=args.seed, cameras=cameras, **cfg, checkpoint_sha256=sha,
                    execution=EXECUTION_VERSION)
    check_resume(out, settings)
    results = out / "results.jsonl"
    # the last row of an episode counts; one that raised is run again
    rows = list({(r["task"], r["index"]): r for r in read_rows(results)}.values())
    done = {(r["task"], r["index"]) for r in rows if r["reason"] != ERROR}
    rows = [r for r in rows if r["reason"] != ERROR]
    pending = [(t, i) for t in tasks for i in range(args.episodes) if (t, i) not in done]
    video_dir = None
    if args.video:
        video_dir = str(out / "videos")
        Path(video_dir).mkdir(exist_ok=True)
    start = time.perf_counter()
    bar = tqdm(total=len(tasks) * args.episodes, initial=len(tasks) * args.episodes - len(pending), unit="episode",
               desc="eval", dynamic_ncols=True)
    jobs = ((args.ckpt, task, index, args.seed + index, cfg, cameras, video_dir) for task, index in pending)
    with WorkerPool(args.backend, args.workers, args.ray_address) as pool, results.open("a") as log:
        for (_, task, index, seed, *_), row in pool.run(evaluate_one, lambda _: next(jobs, None)):
            if row is WORKER_CRASHED:
                row = failed_row(task, index, seed, WORKER_CRASHED)
            row = keep_traceback(out, row)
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
    print(markdown(report, title(report, args.ckpt)))
    print(f"report: {out / 'report.json'}, {out / 'report.md'}, {out / 'report.png'}")
    if report["errors"]:
        message = (f"{report['errors']} episode(s) raised an error and are not counted (tracebacks in "
                   f"{out / 'errors'}); rerun the command to run them again")
        if not args.allow_errors:
            raise EvalError(message + ", or pass --allow-errors")
        print(f"warning: {message}", file=sys.stderr)
    return report


def main(argv=None) -> int:
    args = parse_args(argv)
    import task_defs
    from polarnet_ms.sim.render import RendererError, check_renderer

    def evaluate() -> None:
        check_renderer()
        run(args)

    return run_command(evaluate, (EvalError, RendererError, task_defs.UnknownTaskError),
                       "finished episodes are kept; run the same command again to resume")


if __name__ == "__main__":
    sys.exit(main())
