"""python -m eval.mtmv: scripted expert vs noop, resume, worker-count and backend independence, bad input,
episodes that raise, resumed runs of a changed checkpoint."""

import json

import pytest
import torch
from conftest import run_module

import task_defs
from eval import mtmv as mtmv_module
from polarnet_ms import train

KEYS = ("task", "index", "seed", "variation", "success", "reason", "keysteps", "collision_retries", "moves",
        "flagged_moves", "start_in_margin", "start_blocked")
_evaluate_one = mtmv_module.evaluate_one   # the real one: workers import this module with eval.mtmv unpatched


def evaluate_raising(spec, task, index, *rest):
    """eval.mtmv's episode, except that episode 1's agent cannot be built (it raises in the worker)."""
    return _evaluate_one("no/such/checkpoint.pt" if index == 1 else spec, task, index, *rest)


def mtmv(*args):
    return run_module("eval.mtmv", *args)


def rows(out):
    return sorted(({k: r[k] for k in KEYS} for r in map(json.loads, (out / "results.jsonl").read_text().splitlines())),
                  key=lambda r: (r["task"], r["index"]))


def per_task(out):
    report = json.loads((out / "report.json").read_text())
    return {t: {k: v[k] for k in ("n", "successes", "success_rate", "failures_by_reason")}
            for t, v in report["per_task"].items()}


@pytest.fixture(scope="module")
def expert_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "expert"
    run = mtmv("--ckpt", "expert-scripted", "--episodes", 4, "--workers", 2, "--out", out)
    assert run.returncode == 0, run.stderr[-3000:]
    return out


def test_expert_beats_noop_on_every_task(expert_run, tmp_path, capsys):
    run = mtmv("--ckpt", "noop", "--episodes", 4, "--workers", 2, "--out", tmp_path / "noop")
    assert run.returncode == 0, run.stderr[-3000:]
    expert, noop = per_task(expert_run), per_task(tmp_path / "noop")
    assert set(expert) == set(noop) == set(task_defs.TASKS)
    for task in expert:
        assert expert[task]["success_rate"] >= 0.75
        assert noop[task]["success_rate"] == 0.0 and noop[task]["failures_by_reason"] == {"max_steps": 4}
    for name in ("report.json", "report.md", "report.png"):
        assert (expert_run / name).stat().st_size > 0
    assert "| open_drawer |" in (expert_run / "report.md").read_text()
    assert "Collision mode: **check**" in (expert_run / "report.md").read_text()
    report = json.loads((expert_run / "report.json").read_text())
    assert report["collisions"] == "check" and report["errors"] == 0
    assert report["per_task"]["reach_and_drag"]["flagged_moves"] >= 4   # its drag, flagged, in every episode
    noop_report = json.loads((tmp_path / "noop" / "report.json").read_text())
    assert all(v["flagged_moves"] == 0 for v in noop_report["per_task"].values())  # noop never sets the flag
    assert report["run"]["provenance"]["versions"]["sapien"] == "3.0.3"
    assert all(sum(v["moves_by_planner"].values()) >= v["mean_keysteps"] * v["n"] - v["n"]
               for v in report["per_task"].values())    # every step's move is counted by its planner
    assert report["per_task"]["open_drawer"]["moves_by_planner"]["linear"] >= 4  # the pulls, straight
    lo, hi = report["per_task"]["open_drawer"]["ci95"]
    assert 0.0 <= lo <= report["per_task"]["open_drawer"]["success_rate"] <= hi <= 1.0
    from eval import compare

    assert compare.main([str(expert_run), str(tmp_path / "noop"), "--labels", "expert,noop"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0] == "| task | expert | noop |" and len(table) == 2 + len(task_defs.TASKS) + 2
    assert table[-1] == "| collisions | check | check |"
    drawer = next(line for line in table if line.startswith("| open_drawer |"))
    assert drawer.endswith("| 0 % (0/4); max_steps 4 |") and drawer.count("/4)") == 2
    assert compare.main([str(tmp_path / "missing")]) == 2
    assert "report.json not found" in capsys.readouterr().err


def test_resumed_run_gives_the_same_report(expert_run, tmp_path):
    out = tmp_path / "resumed"
    out.mkdir()
    (out / "config.json").write_text((expert_run / "config.json").read_text())
    lines = (expert_run / "results.jsonl").read_text().splitlines()
    # a run killed 3 episodes before its end, in the middle of writing a row: the torn row is re-run too
    (out / "results.jsonl").write_text("\n".join(lines[:-3]) + "\n" + lines[-3][:40])
    run = mtmv("--ckpt", "expert-scripted", "--episodes", 4, "--workers", 2, "--out", out)
    assert run.returncode == 0, run.stderr[-3000:]
    assert rows(out) == rows(expert_run)
    assert per_task(out) == per_task(expert_run)


def test_results_identical_across_workers_and_backends(expert_run, tmp_path):
    tasks = ["open_drawer", "push_buttons", "stack_blocks"]  # one worker replays a few tasks of the 2-worker run
    run = mtmv("--ckpt", "expert-scripted", "--tasks", ",".join(tasks), "--episodes", 4, "--workers", 1,
               "--out", tmp_path / "one")
    assert run.returncode == 0, run.stderr[-3000:]
    assert rows(tmp_path / "one") == [r for r in rows(expert_run) if r["task"] in tasks]
    run = mtmv("--ckpt", "expert-scripted", "--tasks", "push_buttons", "--episodes", 4, "--workers", 2,
               "--backend", "ray", "--out", tmp_path / "ray")
    assert run.returncode == 0, run.stderr[-3000:]
    assert rows(tmp_path / "ray") == [r for r in rows(expert_run) if r["task"] == "push_buttons"]


def test_polarnet_checkpoint_runs_through_the_harness(small_dataset, tmp_path):
    ckpt_dir = tmp_path / "run"
    assert train.main(["--datasets", str(small_dataset / "push_buttons"), "--out", str(ckpt_dir), "--npoints", "512",
                       "--width", "16", "--num-layers", "1", "--batch-episodes", "2", "--num-steps", "2",
                       "--warmup-steps", "1", "--cache-root", str(tmp_path / "cache")]) == 0
    out = tmp_path / "eval"
    run = mtmv("--ckpt", ckpt_dir / "last.pt", "--tasks", "push_buttons", "--episodes", 2, "--workers", 2,
               "--max-steps", 3, "--cameras", "front,wrist", "--camera-perturb", 1, "--out", out, "--video")
    assert run.returncode == 0, run.stderr[-3000:]
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(results) == 2 and all(not r["reason"].startswith("error") for r in results), results
    assert all(r["time_s"]["policy"] > 0 and r["time_s"]["rendering"] > 0 for r in results)
    assert len(list((out / "videos").glob("*.mp4"))) == 2
    # the checkpoint file changes (same path, other contents): its evaluation is not resumed
    ckpt = torch.load(ckpt_dir / "last.pt", map_location="cpu", weights_only=False)
    ckpt["step"] = ckpt.get("step", 0) + 1
    torch.save(ckpt, ckpt_dir / "last.pt")
    before = (out / "results.jsonl").read_text()
    run = mtmv("--ckpt", ckpt_dir / "last.pt", "--tasks", "push_buttons", "--episodes", 3, "--workers", 1,
               "--max-steps", 3, "--cameras", "front,wrist", "--camera-perturb", 1, "--out", out, "--video")
    assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
    assert "when its contents were different" in run.stderr
    assert (out / "results.jsonl").read_text() == before


@pytest.mark.parametrize("args, message", [
    (["--ckpt", "missing.pt"], "checkpoint missing.pt not found"),
    (["--ckpt", "expert", "--tasks", "open_jar"], "unknown task 'open_jar'"),
    (["--ckpt", "expert", "--cameras", "overhead"], "choose from left_shoulder"),
    (["--ckpt", "expert", "--out", "/proc/polarnet_eval"], "cannot write to /proc/polarnet_eval"),
])
def test_bad_input_is_a_one_line_error(args, message):
    run = mtmv(*args)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip().count("\n") == 0 and message in run.stderr


def test_incompatible_checkpoint_and_changed_settings_are_refused(expert_run, tmp_path):
    torch.save({"schema": 999}, tmp_path / "future.pt")
    run = mtmv("--ckpt", tmp_path / "future.pt")
    assert run.returncode == 2 and "schema 999" in run.stderr
    before = (expert_run / "results.jsonl").read_text()
    run = mtmv("--ckpt", "expert-scripted", "--episodes", 4, "--max-steps", 5, "--out", expert_run)
    assert run.returncode == 2 and "other settings (max_steps)" in run.stderr
    assert (expert_run / "results.jsonl").read_text() == before


def test_an_episode_that_raises_is_no_outcome(tmp_path, monkeypatch, capsys):
    """Episode 1 raises: reason ``error``, its traceback beside the report, no success rate counts it, the
    run exits 2 (0 with --allow-errors), and a resumed run runs it again."""
    monkeypatch.setattr(mtmv_module, "evaluate_one", evaluate_raising)
    out = tmp_path / "noop"
    args = ["--ckpt", "noop", "--tasks", "open_drawer", "--episodes", "3", "--workers", "1", "--max-steps", "2",
            "--out", str(out)]
    assert mtmv_module.main(args) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]                # after tqdm's bar
    assert last.startswith("error: 1 episode(s) raised an error") and last.endswith("or pass --allow-errors")
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["reason"] for r in sorted(results, key=lambda r: r["index"])] == ["max_steps", "error", "max_steps"]
    raised = next(r for r in results if r["reason"] == "error")
    assert "traceback" not in raised and "no/such/checkpoint.pt" in raised["error"]
    text = (out / "errors" / "open_drawer-1000001.txt").read_text()
    assert text.startswith("Traceback") and "no/such/checkpoint.pt" in text
    report = json.loads((out / "report.json").read_text())
    drawer = report["per_task"]["open_drawer"]
    counts = (drawer["n"], drawer["errors"], drawer["failures_by_reason"], report["errors"])
    assert counts == (2, 1, {"max_steps": 2}, 1)
    assert "raised an error" in (out / "report.md").read_text()
    # resumed: only the episode that raised runs again (and raises again)
    assert mtmv_module.main(args + ["--allow-errors"]) == 0
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["index"] for r in results].count(1) == 2 and len(results) == 4
    assert json.loads((out / "report.json").read_text())["per_task"]["open_drawer"]["n"] == 2


def test_a_resumed_run_checks_the_checkpoint_file_and_the_execution(tmp_path):
    from eval.harness import EXECUTION_VERSION

    out = tmp_path / "run"
    out.mkdir()
    ckpt = tmp_path / "a.pt"
    ckpt.write_bytes(b"weights, first version")
    settings = dict(agent=str(ckpt), seed=1, checkpoint_sha256=mtmv_module.file_sha256(ckpt),
                    execution=EXECUTION_VERSION)
    mtmv_module.check_resume(out, settings)                   # a new run: settings written
    mtmv_module.check_resume(out, dict(settings))             # the same: resumed
    ckpt.write_bytes(b"weights, second version")
    changed = dict(settings, checkpoint_sha256=mtmv_module.file_sha256(ckpt))
    with pytest.raises(mtmv_module.EvalError, match="when its contents were different"):
        mtmv_module.check_resume(out, changed)
    with pytest.raises(mtmv_module.EvalError, match=r"other settings \(execution\)"):
        mtmv_module.check_resume(out, dict(settings, execution=EXECUTION_VERSION + 1))
    old = tmp_path / "old"                                    # written before the execution was recorded
    old.mkdir()
    (old / "config.json").write_text(json.dumps(dict(agent="expert", seed=1)))
    with pytest.raises(mtmv_module.EvalError, match=r"other settings \(execution\)"):
        mtmv_module.check_resume(old, dict(agent="expert", seed=1, checkpoint_sha256=None, execution=EXECUTION_VERSION))
