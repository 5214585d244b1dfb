"""Collect the experts' measured success rates into docs/results/expert_rates.json (read by tasks_doc.py).

    .venv/bin/python scripts/expert_rates.py --datasets data/demos/* \
        --ignore runs/eval/expert-all-ignore --check runs/eval/expert-all-check

``scripted``: demo_gen's attempts over the seeds a dataset was made from (its ``summary.json``);
``pose_only_ignore`` / ``pose_only_check``: ``eval.mtmv --ckpt expert`` in each collision mode (its
``report.json``). Each entry is ``[successes, attempts]``; a task or field not given keeps its old entry.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

RATES = Path(__file__).resolve().parents[1] / "docs" / "results" / "expert_rates.json"


def scripted_rates(dirs: list[Path]) -> dict[str, list[int]]:
    out = {}
    for d in dirs:
        s = json.loads((d / "summary.json").read_text())
        out[s["task"]] = [s["successes"], s["attempts"]]
    return out


def evaluated_rates(run: Path, mode: str) -> dict[str, list[int]]:
    """``run``'s per-task [successes, episodes]; ValueError if it ran in another collision mode."""
    report = json.loads((run / "report.json").read_text())
    if report["collisions"] != mode:
        raise ValueError(f"{run} ran with --collisions {report['collisions']}, not {mode}")
    return {task: [v["successes"], v["n"]] for task, v in report["per_task"].items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", nargs="*", default=[], type=Path, help="demo_gen dataset directories")
    p.add_argument("--ignore", type=Path, help="eval.mtmv run of --ckpt expert with --collisions ignore")
    p.add_argument("--check", type=Path, help="eval.mtmv run of --ckpt expert with --collisions check")
    p.add_argument("--out", type=Path, default=RATES)
    args = p.parse_args(argv)
    try:
        fields = {"scripted": scripted_rates(args.datasets)}
        for mode in ("ignore", "check"):
            if getattr(args, mode):
                fields[f"pose_only_{mode}"] = evaluated_rates(getattr(args, mode), mode)
    except (OSError, KeyError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rates = json.loads(args.out.read_text()) if args.out.exists() else {}
    for field, per_task in fields.items():
        for task, value in per_task.items():
            rates.setdefault(task, {})[field] = value
    args.out.write_text(json.dumps(dict(sorted(rates.items())), indent=1) + "\n")
    print(f"{args.out}: {len(rates)} tasks")
    return 0


if __name__ == "__main__":
    sys.exit(main())
