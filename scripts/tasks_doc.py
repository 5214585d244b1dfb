"""Write docs/TASKS.md from the task registry, the task modules' docstrings and the measured expert rates.

  .venv/bin/python scripts/tasks_doc.py            # rewrite docs/TASKS.md
  .venv/bin/python scripts/tasks_doc.py --check    # exit 1 if docs/TASKS.md is not what this writes

Per task: the variation count, one instruction per kind of variation, the success rule and the
departures from RLBench (both from the module's docstring), the expert's success rates (read from
docs/results/expert_rates.json; "not measured" where a task or field is missing) and the picture
docs/tasks/<task>.png (scripts/contact_sheets.py renders it). Nothing here runs a simulation.
"""

from __future__ import annotations

import argparse
import inspect
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "TASKS.md"
RATES = ROOT / "docs" / "results" / "expert_rates.json"
# expert_rates.json: {"<task>": {field: [successes, attempts]}}; the fields, in the order shown
RATE_FIELDS = {
    "scripted": "scripted expert (as demo_gen runs it)",
    "pose_only_ignore": "pose-only expert, `--collisions ignore`",
    "pose_only_check": "pose-only expert, `--collisions check`",
}
# docstring sections: a line starting with one of these names ("Success:", "Scene (remark):", "Expert (5
# waypoints): ...", "Expert, per target button, ...") starts one; a blank line ends it
SECTION = re.compile(r"^(Variations|Randomisation|Scene|Success|Expert|Frames|Deviations|Port choices|Grasping|"
                     r"Known expert failure)(?=[ :,(])(?: \(([^)]*)\))?:?\s*(.*)$")
DEPARTURES = ("Deviations", "Port choices", "Grasping")


class TasksDocError(RuntimeError):
    """Bad input (a malformed rates file); printed as one line."""


def sections(doc: str) -> dict[str, tuple[str, str]]:
    """A task docstring -> {section: (remark in parentheses or "", text on one line)}; "summary" is the
    first line's text after the dash."""
    lines = doc.replace("``", "`").strip().splitlines()   # reST literals -> Markdown code
    out = {"summary": ("", lines[0].split("—", 1)[-1].strip())}
    current = None
    for line in lines[1:]:
        match = SECTION.match(line)
        if match:
            current = match.group(1)
            out[current] = (match.group(2) or "", match.group(3))
        elif current and line.strip():
            remark, text = out[current]
            out[current] = (remark, f"{text} {line.strip()}".strip())
        elif not line.strip():
            current = None  # a blank line ends a section
    return out


def instruction_kinds(task: str) -> list[tuple[list[int], str]]:
    """Variations grouped by the shape of their first instruction (the words shared by every variation's
    first instruction kept, the others masked): [(variations, first instruction of the first)]."""
    import task_defs

    firsts = [task_defs.instructions(task, v)[0] for v in range(task_defs.variation_count(task))]
    tokens = [re.findall(r"[\w'-]+|[^\w\s]", s) for s in firsts]
    common = set.intersection(*map(set, tokens))
    groups: dict[str, list[int]] = {}
    for v, words in enumerate(tokens):
        shape = re.sub(r"(_ )+_", "_", " ".join(w if w in common else "_" for w in words))
        groups.setdefault(shape, []).append(v)
    return [(vs, firsts[vs[0]]) for vs in groups.values()]


def load_rates(path: Path = RATES) -> dict:
    """expert_rates.json, checked: each given field is [successes, attempts] with 0 <= s <= n, n > 0."""
    if not path.exists():
        return {}
    try:
        rates = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TasksDocError(f"{path} is not valid JSON ({exc})") from None
    if not isinstance(rates, dict):
        raise TasksDocError(f"{path} must hold an object {{task: {{field: [successes, attempts]}}}}")
    for task, fields in rates.items():
        for field, value in (fields or {}).items():
            ok = (isinstance(value, list) and len(value) == 2 and all(isinstance(x, int) for x in value)
                  and 0 <= value[0] <= value[1] and value[1] > 0)
            if field in RATE_FIELDS and not ok:
                raise TasksDocError(f"{path}: {task}.{field} is {value!r}; give [successes, attempts] "
                                    f"with 0 <= successes <= attempts")
    return rates


def rate_text(value) -> str:
    if value is None:
        return "not measured"
    s, n = value
    return f"{100 * s / n:.0f} % ({s}/{n})"


def variations_text(vs: list[int]) -> str:
    if len(vs) == 1:
        return f"variation {vs[0]}"
    if vs == list(range(vs[0], vs[-1] + 1)):
        return f"variations {vs[0]}–{vs[-1]}"
    return f"{len(vs)} variations ({', '.join(map(str, vs[:3]))}, …)"


def task_section(task: str, rates: dict) -> list[str]:
    import task_defs

    cls = task_defs.task_class(task)
    parts = sections(inspect.getdoc(sys.modules[cls.__module__]) or "")
    count = task_defs.variation_count(task)
    templates = len(task_defs.instructions(task, 0))
    lines = [f"## {task}", "", f"{parts['summary'][1][:1].upper()}{parts['summary'][1][1:]}", "",
             f'<img src="tasks/{task}.png" width="320" alt="{task}: the four cameras at reset">', "",
             f"- **Env id**: `{task_defs.env_id(task)}`; **variations**: {count} "
             f"({templates} instruction templates for variation 0)."]
    if "Variations" in parts:
        lines.append(f"- **What varies**: {parts['Variations'][1]}")
    lines.append("- **Instructions** (one per kind of variation):")
    for vs, text in instruction_kinds(task):
        lines.append(f"  - {variations_text(vs)}: \"{text}\"")
    lines.append(f"- **Success**: {parts.get('Success', ('', 'not stated in the docstring'))[1]}")
    measured = rates.get(task) or {}
    lines.append("- **Expert success**: " + "; ".join(f"{label} {rate_text(measured.get(field))}"
                                                       for field, label in RATE_FIELDS.items()) + ".")
    departures = [f"{name}: {parts[name][1]}" for name in DEPARTURES if name in parts]
    remark = parts.get("Scene", ("", ""))[0]
    if "our design" in remark or "RLBench" in remark:   # "Scene (RLBench's model is unavailable; ...)"
        departures.insert(0, f"Scene: {remark}.")
    none = "none listed in its docstring beyond the suite-wide differences above."
    lines.append("- **Where it differs from RLBench**: " + (" ".join(departures) if departures else none))
    return lines + [""]


def render(rates: dict) -> str:
    import task_defs

    total = sum(task_defs.variation_count(t) for t in task_defs.TASKS)
    head = [
        "# The 18 tasks",
        "",
        "<!-- Written by scripts/tasks_doc.py from task_defs/ and docs/results/expert_rates.json; do not edit by "
        "hand: edit those and run `.venv/bin/python scripts/tasks_doc.py` (a test fails while this file is stale). -->",
        "",
        f"RLBench's 18 PerAct tasks, {total} variations, in the registry's order. Each section comes from the task "
        "module's docstring (`task_defs/<task>.py`, which says more: randomisation, scene, expert waypoints). "
        "The picture shows three seeds at reset through the four cameras (left shoulder, right shoulder, wrist, "
        "front).",
        "",
        "Expert success rates: *scripted* is the expert as `python -m demo_gen` runs it (its per-waypoint "
        "straight-line and collision flags); *pose-only* is `python -m eval.mtmv --ckpt expert`, the expert's "
        "waypoints handed to the evaluator as a policy's poses and gripper states, with collisions ignored "
        "(PolarNet's protocol) or checked (the default): the ceiling a policy faces. \"not measured\" means the "
        "figure is not in docs/results/expert_rates.json yet.",
        "",
        "Suite-wide differences from RLBench: the scenes are rebuilt from primitives and procedural meshes "
        "(RLBench's CoppeliaSim models are not reused), and a grasped object is held by the fingers' friction "
        "(RLBench attaches it to the gripper). The instructions are RLBench's templates, word for word.",
        "",
        "| task | variations | scripted | pose-only, ignore | pose-only, check |",
        "|---|---|---|---|---|",
    ]
    for task in task_defs.TASKS:
        measured = rates.get(task) or {}
        head.append(f"| [{task}](#{task}) | {task_defs.variation_count(task)} | "
                    + " | ".join(rate_text(measured.get(f)) for f in RATE_FIELDS) + " |")
    body = [""]
    for task in task_defs.TASKS:
        body += task_section(task, rates)
    return "\n".join(head + body).rstrip() + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 if docs/TASKS.md is stale; write nothing")
    p.add_argument("--rates", type=Path, default=RATES)
    args = p.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    try:
        text = render(load_rates(args.rates))
    except TasksDocError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC} is stale: run .venv/bin/python scripts/tasks_doc.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(text)
    print(DOC)
    return 0


if __name__ == "__main__":
    sys.exit(main())
