"""Turn per-episode results into the report: JSON, a Markdown table and a bar chart.

An episode that raised (reason ``error``: a bug, not an outcome) is not counted in any success rate;
each task says how many it had (``errors``) and the run's total is ``errors``.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from polarnet_ms.atomic import atomic_path
from polarnet_ms.jsonlog import write_json, write_text


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval for a success rate (sensible at 0 % and 100 % too)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


ERROR = "error"  # the reason of a row whose episode raised
MOVE_COUNTS = ("collision_retries", "flagged_moves", "start_in_margin", "start_blocked")


def summarise(rows: list[dict], tasks: list[str], collisions: str | None = None) -> dict:
    per_task = {}
    for task in tasks:
        errors = sum(r["task"] == task and r["reason"] == ERROR for r in rows)
        mine = [r for r in rows if r["task"] == task and r["reason"] != ERROR]
        wins = sum(r["success"] for r in mine)
        feasible = [r for r in mine if r["reason"] != "reset_infeasible"]
        time_s = {k: float(np.mean([r["time_s"][k] for r in mine]))
                  for k in ("policy", "planning", "simulation", "rendering")} if mine else {}
        per_task[task] = dict(
            n=len(mine), successes=wins, success_rate=wins / len(mine) if mine else 0.0,
            ci95=wilson_interval(wins, len(mine)),
            failures_by_reason=dict(Counter(r["reason"] for r in mine if not r["success"])),
            reset_infeasible=len(mine) - len(feasible),
            success_rate_feasible=wins / len(feasible) if feasible else 0.0,  # infeasible resets left out
            errors=errors,
            mean_keysteps=float(np.mean([r["keysteps"] for r in mine])) if mine else 0.0,
            # rows written before a counter existed count none
            **{k: sum(r.get(k, 0) for r in mine) for k in MOVE_COUNTS},
            # moves by planner; rows written before this field count none
            moves_by_planner=dict(sum((Counter(r.get("moves", {})) for r in mine), Counter())),
            mean_episode_s=float(np.mean([r["wall_s"] for r in mine])) if mine else 0.0,
            mean_time_s=time_s)
    rates = [v["success_rate"] for v in per_task.values()]
    return dict(per_task=per_task, mean_success_rate=float(np.mean(rates)) if rates else 0.0,
                episodes=sum(v["n"] for v in per_task.values()),
                errors=sum(v["errors"] for v in per_task.values()), collisions=collisions)


COLLISION_MODES = {"check": "collision-checked plans; a move whose action sets ignore-collisions is unchecked",
                   "ignore": "no collision checks (PolarNet's published protocol)"}


def markdown(report: dict, title: str) -> str:
    mode = report.get("collisions")
    lines = [f"# {title}", ""]
    if mode:
        lines += [f"Collision mode: **{mode}** ({COLLISION_MODES.get(mode, mode)}).", ""]
    lines += ["| task | success | 95% CI | n | failures | success, feasible resets only | flagged moves |",
              "|---|---|---|---|---|---|---|"]
    for task, v in report["per_task"].items():
        lo, hi = v["ci95"]
        fails = ", ".join(f"{k} {n}" for k, n in sorted(v["failures_by_reason"].items())) or "-"
        feasible = f"{100 * v['success_rate_feasible']:.1f}% of {v['n'] - v['reset_infeasible']}"
        lines.append(f"| {task} | {100 * v['success_rate']:.1f}% | {100 * lo:.0f}–{100 * hi:.0f}% | {v['n']} | "
                     f"{fails} | {feasible} | {v.get('flagged_moves', 0)} |")
    lines.append(f"| **mean** | **{100 * report['mean_success_rate']:.1f}%** | | {report['episodes']} | "
                 f"reset_infeasible {sum(v['reset_infeasible'] for v in report['per_task'].values())} | | "
                 f"{sum(v.get('flagged_moves', 0) for v in report['per_task'].values())} |")
    if report.get("errors"):
        lines += ["", f"**{report['errors']} episode(s) raised an error** and are not counted above "
                      "(tracebacks in errors/): "
                      + ", ".join(f"{t} {v['errors']}" for t, v in report["per_task"].items() if v["errors"])]
    return "\n".join(lines) + "\n"


def bar_chart(report: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(report["per_task"])
    rates = np.array([report["per_task"][t]["success_rate"] for t in tasks]) * 100
    lo = rates - np.array([report["per_task"][t]["ci95"][0] for t in tasks]) * 100
    hi = np.array([report["per_task"][t]["ci95"][1] for t in tasks]) * 100 - rates
    fig, ax = plt.subplots(figsize=(max(4, 0.6 * len(tasks) + 2), 3.5))
    ax.bar(tasks, rates, yerr=np.clip([lo, hi], 0, None), capsize=3, color="#4c78a8")
    ax.axhline(report["mean_success_rate"] * 100, color="#e45756", linestyle="--", label="mean")
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate (%)")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def title(report: dict, agent: str) -> str:
    mode = f", --collisions {report['collisions']}" if report.get("collisions") else ""
    return f"{agent}{mode}: {report['episodes']} episodes"


def write_report(out: Path, rows: list[dict], tasks: list[str], meta: dict) -> dict:
    report = dict(summarise(rows, tasks, meta["config"].get("collisions")), run=meta)
    title_ = title(report, meta["config"]["agent"])
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown(report, title_))
    bar_chart(report, out / "report.png", title_)
    return report
