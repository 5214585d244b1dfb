"""python -m eval.compare — evaluation runs side by side, one row per task.

    .venv/bin/python -m eval.compare runs/eval/expert-check runs/eval/expert-ignore [--labels check,ignore]
    .venv/bin/python -m eval.compare runs/eval/A runs/eval/B --label "PolarNet, 3 tasks" --label expert

Reads each run directory's ``report.json`` (written by ``eval.mtmv``) and prints a Markdown table: per
task and run, the success rate over its episodes and the failure reasons (and episodes that raised,
which no rate counts); then each run's mean and its collision mode. A task a run did not evaluate
shows as "–".
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


class CompareError(Exception):
    pass


def load_report(run: Path) -> dict:
    path = run / "report.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CompareError(f"{path} not found: give run directories written by `python -m eval.mtmv --out DIR`")
    except json.JSONDecodeError as exc:
        raise CompareError(f"{path} is not valid JSON ({exc}): rerun that evaluation (it resumes)")


def cell(stats: dict | None) -> str:
    if stats is None:
        return "–"
    failures = ", ".join(f"{reason} {n}" for reason, n in sorted(stats["failures_by_reason"].items()))
    if stats.get("errors"):
        failures = ", ".join(filter(None, [failures, f"raised {stats['errors']} (not counted)"]))
    text = f"{100 * stats['success_rate']:.0f} % ({stats['successes']}/{stats['n']})"
    return f"{text}; {failures}" if failures else text


def table(reports: list[dict], labels: list[str]) -> str:
    tasks = sorted({t for r in reports for t in r["per_task"]})
    lines = ["| task | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for task in tasks:
        lines.append(f"| {task} | " + " | ".join(cell(r["per_task"].get(task)) for r in reports) + " |")
    means = [f"**{100 * r['mean_success_rate']:.1f} %** ({r['episodes']} episodes)" for r in reports]
    lines.append("| **mean** | " + " | ".join(means) + " |")
    modes = [r.get("collisions") or r.get("run", {}).get("config", {}).get("collisions") or "?" for r in reports]
    lines.append("| collisions | " + " | ".join(modes) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m eval.compare", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="run directories of eval.mtmv (each holds report.json)")
    p.add_argument("--label", action="append", default=None,
                   help="a column name, once per run in order (may contain commas; default: the directory names)")
    p.add_argument("--labels", default="", help="comma-separated column names (the older form; no commas inside)")
    args = p.parse_args(argv)
    if args.label and args.labels:
        print("error: give --label (once per run) or --labels (comma-separated), not both", file=sys.stderr)
        return 2
    labels = args.label or (args.labels.split(",") if args.labels else [run.name for run in args.runs])
    if len(labels) != len(args.runs):
        print(f"error: {len(labels)} labels for {len(args.runs)} runs: give one label per run", file=sys.stderr)
        return 2
    try:
        print(table([load_report(run) for run in args.runs], labels))
    except CompareError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
