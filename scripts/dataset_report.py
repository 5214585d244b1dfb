"""What making each dataset took: the scripted expert's success over the seeds tried, and the wall time.

    .venv/bin/python scripts/dataset_report.py data/demos/* [--json out.json]

demo_gen tries seeds from ``--seed-start`` upwards and keeps each successful demo until it has
``--episodes`` of them; every directory's ``summary.json`` records the attempts, the failures by
reason and the wall time. Over a 100-demo dataset this is the expert's success rate over at least 100
consecutive seeds (a seed whose scene the reset re-draws counts once, under its final scene).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def dataset_row(task_dir: Path) -> dict:
    """-> the generation figures of one dataset directory; ValueError when it has no summary yet."""
    path = task_dir / "summary.json"
    if not path.exists():
        raise ValueError(f"{task_dir} has no summary.json: its generation has not finished (run demo_gen on it "
                         f"again to resume)")
    s = json.loads(path.read_text())
    return dict(task=s["task"], kept=s["kept"], attempts=s["attempts"], successes=s["successes"],
                seeds=(s["seeds"]["first"], s["seeds"]["last"]), failures=s["failures"],
                wall_s=s["timing"]["wall_s"], workers=s["timing"]["workers"],
                median_demo_s=s["timing"]["median_demo_s"], commit=s["provenance"]["git_commit"][:7])


def markdown(rows: list[dict]) -> str:
    lines = ["| task | kept | seeds | expert success | failures | wall (workers) |", "|---|---|---|---|---|---|"]
    for r in rows:
        failures = ", ".join(f"{reason} {n}" for reason, n in sorted(r["failures"].items())) or "–"
        lines.append(f"| {r['task']} | {r['kept']} | {r['seeds'][0]}–{r['seeds'][1]} | "
                     f"{100 * r['successes'] / r['attempts']:.0f} % ({r['successes']}/{r['attempts']}) | {failures} | "
                     f"{r['wall_s']:.0f} s ({r['workers']}) |")
    total = sum(r["wall_s"] for r in rows)
    attempts, successes = sum(r["attempts"] for r in rows), sum(r["successes"] for r in rows)
    if len(rows) > 1 and attempts:
        lines.append(f"| **all {len(rows)}** | {sum(r['kept'] for r in rows)} | | "
                     f"**{100 * successes / attempts:.1f} %** ({successes}/{attempts}) | | {total / 60:.0f} min |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from polarnet_ms.cli import dataset_table_command

    return dataset_table_command(argv, __doc__.split("\n\n")[0], dataset_row, markdown,
                                 (ValueError, KeyError))


if __name__ == "__main__":
    sys.exit(main())
