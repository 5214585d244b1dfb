"""Success rate along a training run: evaluate its step_<N>.pt checkpoints with eval.mtmv, then plot.

    .venv/bin/python scripts/training_curve.py --run runs/od --tasks open_drawer --episodes 25 \
        --png docs/results/open_drawer.png [--every 300 | --steps 300,500] [--collisions check] [--workers 2]

Each checkpoint is evaluated once into RUN/eval/step_<N>-<collisions>/ (the evaluator resumes an
interrupted one); the same test seeds for every checkpoint. Checkpoints evaluated by an earlier call
with the same tasks, episodes and collision mode stay on the curve. The plot shows success per task against
training steps and against training wall time, with the validation position error beside it
(RUN/val.jsonl). RUN/curve.json holds the figures. Wall time comes from TensorBoard's clock with pauses left out
(``tb_wall_clock``), else from the checkpoints' ``wall_s`` (which leaves out stopped time).

A staged recipe's committed exports make the same curve: ``--history checkpoints/multitask18.pt`` first
writes every version of that file in the git history (of the same model config as the newest) into
RUN/step_<N>.pt, N its step, then evaluates them as above (``--run runs/mt18-history --every 1``).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from polarnet_ms.atomic import atomic_path
from polarnet_ms.checkpoint import load_checkpoint
from task_defs import UnknownTaskError, select


def checkpoints(run: Path, every: int, steps: set[int]) -> list[tuple[int, Path]]:
    """The run's step_<N>.pt whose N is in ``steps`` (when given), else a multiple of ``every``."""
    found = sorted((int(m.group(1)), p) for p in run.glob("step_*.pt")
                   if (m := re.fullmatch(r"step_(\d+)\.pt", p.name)))
    return [(s, p) for s, p in found if (s in steps if steps else s % every == 0)]


def from_history(path: Path, run: Path) -> list[int]:
    """Write each committed version of checkpoint ``path`` whose model config is the newest one's into
    ``run``/step_<N>.pt (N: its step; the newest commit of a step wins); -> the steps written."""
    repo = ["git", "-C", str(path.parent)]
    name = subprocess.run([*repo, "ls-files", "--full-name", path.name], check=True, capture_output=True,
                          text=True).stdout.strip()
    commits = subprocess.run([*repo, "log", "--format=%H", "--", path.name], check=True, capture_output=True,
                             text=True).stdout.split()
    if not name or not commits:
        raise SystemExit(f"error: {path} has no committed versions in git; give a tracked checkpoint")
    run.mkdir(parents=True, exist_ok=True)
    newest, steps = None, []
    for commit in commits:                                      # newest first
        blob = subprocess.run([*repo, "show", f"{commit}:{name}"], check=True, capture_output=True).stdout
        with atomic_path(run / f".{commit}.pt") as tmp:
            tmp.write_bytes(blob)
        version = run / f".{commit}.pt"
        ck = load_checkpoint(version)
        newest = newest or ck["model_config"]
        target = run / f"step_{ck['step']}.pt"
        if ck["model_config"] == newest and ck["step"] not in steps:
            steps.append(ck["step"])
            version.replace(target)
        else:
            version.unlink()
    return sorted(steps)


def tb_wall_clock(run: Path) -> dict[int, float]:
    """step -> training seconds from TensorBoard's wall times. A gap between two logged steps longer than
    3x the median gap is a pause (the run stopped, resumed, or shared the machine with an evaluation) and
    counts as one median gap."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    if "loss/total" not in acc.Tags()["scalars"]:
        return {}
    events = sorted(acc.Scalars("loss/total"), key=lambda e: e.wall_time)
    gaps = np.diff([e.wall_time for e in events])
    typical = float(np.median(gaps)) if len(gaps) else 0.0
    clock, total = {events[0].step: 0.0}, 0.0
    for e, gap in zip(events[1:], gaps):
        total += gap if gap <= 3 * typical else typical
        clock[e.step] = total
    return clock


def earlier_report(out: Path, args) -> dict | None:
    """The report already in ``out`` when it was made with these tasks, episodes and collision mode."""
    path = out / "report.json"
    if not path.exists():
        return None
    report = json.loads(path.read_text())
    cfg = report["run"]["config"]
    same = (cfg["tasks"] == args.tasks.split(",") and cfg["episodes"] == args.episodes
            and cfg["collisions"] == args.collisions)
    return report if same else None


def evaluate(ckpt: Path, out: Path, args) -> dict:
    report = out / "report.json"
    if earlier_report(out, args) is None:
        cmd = [sys.executable, "-m", "eval.mtmv", "--ckpt", str(ckpt), "--tasks", args.tasks, "--episodes",
               str(args.episodes), "--workers", str(args.workers), "--collisions", args.collisions, "--out", str(out)]
        subprocess.run(cmd, check=True)
    return json.loads(report.read_text())


def plot(points: list[dict], val: list[dict], tasks: list[str], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    steps = [p["step"] for p in points]
    hours = [p["wall_h"] for p in points]
    many = len(tasks) > 6          # then thin lines without bands or names, under the mean over the tasks
    for task in tasks:
        rate = [100 * p["success"][task] for p in points]
        lo = [100 * p["ci95"][task][0] for p in points]
        hi = [100 * p["ci95"][task][1] for p in points]
        for ax, x in ((axes[0], steps), (axes[1], hours)):
            ax.plot(x, rate, marker="o", label=None if many else task, lw=0.6 if many else 1.5,
                    ms=2 if many else 6, alpha=0.45 if many else 1.0)
            if not many:
                ax.fill_between(x, lo, hi, alpha=0.15)
    if len(tasks) > 1:
        for ax, x in ((axes[0], steps), (axes[1], hours)):
            ax.plot(x, [100 * p["mean_success"] for p in points], color="black", lw=2.5, marker="s",
                    label=f"mean of {len(tasks)} tasks")
    for ax, label in ((axes[0], "training step"), (axes[1], "training wall time (h)")):
        ax.set_xlabel(label)
        ax.set_ylabel("success (%), 95% CI")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if val:
        axes[2].plot([v["step"] for v in val], [v["pos_cm_median"] for v in val], label="position error, median (cm)")
        axes[2].plot([v["step"] for v in val], [v["rot_deg_median"] for v in val], label="rotation error, median (deg)")
        axes[2].set_xlabel("training step")
        axes[2].set_yscale("log")
        axes[2].set_title("held-out keysteps", fontsize=9)
        axes[2].legend(fontsize=8)
        axes[2].grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--tasks", required=True, help="comma-separated tasks to evaluate, or 'all'")
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--every", type=int, default=300, help="evaluate checkpoints whose step is a multiple of this")
    p.add_argument("--steps", default="", help="comma-separated steps to evaluate instead of --every")
    p.add_argument("--collisions", choices=("check", "ignore"), default="check")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--png", type=Path, required=True)
    p.add_argument("--history", type=Path, default=None,
                   help="a committed checkpoint: evaluate its versions in the git history (written into --run)")
    args = p.parse_args()
    try:
        args.tasks = ",".join(select(args.tasks))  # the evaluator's report lists the tasks by name
    except UnknownTaskError as exc:
        raise SystemExit(f"error: {exc}") from None
    tasks = args.tasks.split(",")
    if args.history is not None:
        print(f"versions of {args.history} in git, by step: {from_history(args.history, args.run)}")
    clock = tb_wall_clock(args.run) if (args.run / "tb").exists() else {}
    points = []
    steps = {int(s) for s in args.steps.split(",") if s}
    chosen = checkpoints(args.run, args.every, steps)
    # Checkpoints evaluated by an earlier call with the same settings stay on the curve.
    earlier = [(s, c) for s, c in checkpoints(args.run, 1, set())
               if (s, c) not in chosen and earlier_report(args.run / "eval" / f"step_{s}-{args.collisions}", args)]
    for step, ckpt in sorted(chosen + earlier):
        report = evaluate(ckpt, args.run / "eval" / f"step_{step}-{args.collisions}", args)
        wall = clock.get(step) or load_checkpoint(ckpt).get("wall_s", np.nan)
        per = report["per_task"]
        points.append(dict(step=step, wall_h=wall / 3600, success={t: per[t]["success_rate"] for t in tasks},
                           mean_success=float(np.mean([per[t]["success_rate"] for t in tasks])),
                           ci95={t: per[t]["ci95"] for t in tasks},
                           failures={t: per[t]["failures_by_reason"] for t in tasks}))
        print(json.dumps(points[-1]))
    val_path = args.run / "val.jsonl"
    val = [json.loads(line) for line in val_path.read_text().splitlines() if line.strip()] if val_path.exists() else []
    (args.run / "curve.json").write_text(json.dumps(dict(points=points, val=val, episodes=args.episodes,
                                                         collisions=args.collisions), indent=1))
    plot(points, val, tasks, args.png, f"PolarNet {args.run.name}: {args.episodes} test episodes per task, "
         f"--collisions {args.collisions}")
    print(f"plot: {args.png}")


if __name__ == "__main__":
    main()
