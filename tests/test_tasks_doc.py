"""docs/TASKS.md is what scripts/tasks_doc.py writes from the registry, the docstrings and the expert
rates file; missing rates read "not measured"; the pictures it shows exist and stay small."""

import importlib.util
import json
import re
from pathlib import Path

import pytest

import task_defs

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("tasks_doc", ROOT / "scripts" / "tasks_doc.py")
tasks_doc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tasks_doc)


def test_tasks_doc_is_not_stale():
    current = tasks_doc.render(tasks_doc.load_rates())
    assert (ROOT / "docs" / "TASKS.md").read_text() == current, \
        "docs/TASKS.md is stale: run .venv/bin/python scripts/tasks_doc.py"
    assert tasks_doc.main(["--check"]) == 0


def test_every_task_has_its_count_instructions_success_rule_and_picture():
    text = (ROOT / "docs" / "TASKS.md").read_text()
    sections = dict(re.findall(r"^## (\w+)\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M))
    assert list(sections) == list(task_defs.TASKS)
    for task, body in sections.items():
        assert f"**variations**: {task_defs.variation_count(task)} " in body
        assert f'"{task_defs.instructions(task, 0)[0]}"' in body
        assert "**Success**: not stated" not in body and "**Success**: " in body
        assert f'src="tasks/{task}.png"' in body and (ROOT / "docs" / "tasks" / f"{task}.png").is_file()
    assert "3 instruction templates" in sections["open_drawer"]
    assert sections["push_buttons"].count("  - ") == 3   # one, two and three buttons
    assert "Scene: RLBench's model is unavailable; this is our design." in sections["turn_tap"]


def test_pictures_stay_small():
    total = sum((ROOT / "docs" / "tasks" / f"{t}.png").stat().st_size for t in task_defs.TASKS)
    assert total < 3_000_000


def test_rates_are_shown_and_missing_ones_read_not_measured(tmp_path):
    path = tmp_path / "rates.json"
    path.write_text(json.dumps({"open_drawer": {"scripted": [97, 100], "pose_only_check": [24, 25]}}))
    text = tasks_doc.render(tasks_doc.load_rates(path))
    assert "| [open_drawer](#open_drawer) | 3 | 97 % (97/100) | not measured | 96 % (24/25) |" in text
    assert "| [turn_tap](#turn_tap) | 2 | not measured | not measured | not measured |" in text
    assert tasks_doc.load_rates(tmp_path / "absent.json") == {}


@pytest.mark.parametrize("content", ['{"open_drawer": {"scripted": [5, 3]}}', '{"open_drawer": {"scripted": 0.9}}',
                                     "[1, 2]", "{not json"])
def test_a_malformed_rates_file_is_one_line(tmp_path, content):
    path = tmp_path / "rates.json"
    path.write_text(content)
    with pytest.raises(tasks_doc.TasksDocError) as err:
        tasks_doc.load_rates(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_expert_rates_collects_datasets_and_both_evaluations(tmp_path):
    spec = importlib.util.spec_from_file_location("expert_rates", ROOT / "scripts" / "expert_rates.py")
    rates = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rates)
    (tmp_path / "turn_tap").mkdir()
    (tmp_path / "turn_tap" / "summary.json").write_text(json.dumps({"task": "turn_tap", "successes": 100,
                                                                    "attempts": 103}))
    for mode, wins in (("ignore", 25), ("check", 23)):
        (tmp_path / mode).mkdir()
        (tmp_path / mode / "report.json").write_text(json.dumps(
            {"collisions": mode, "per_task": {"turn_tap": {"successes": wins, "n": 25}}}))
    out = tmp_path / "rates.json"
    out.write_text(json.dumps({"close_jar": {"scripted": [99, 100]}}))     # kept: not measured again
    args = ["--datasets", str(tmp_path / "turn_tap"), "--ignore", str(tmp_path / "ignore"), "--out", str(out)]
    assert rates.main([*args, "--check", str(tmp_path / "check")]) == 0
    assert json.loads(out.read_text()) == {"close_jar": {"scripted": [99, 100]}, "turn_tap": {
        "scripted": [100, 103], "pose_only_ignore": [25, 25], "pose_only_check": [23, 25]}}
    assert rates.main([*args, "--check", str(tmp_path / "ignore")]) == 2   # a run of the other mode
