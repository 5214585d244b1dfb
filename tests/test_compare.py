"""python -m eval.compare's column labels: repeated --label (commas allowed) or the older --labels a,b."""

import json

from eval import compare


def fake_run(path, successes):
    path.mkdir()
    failures = {"max_steps": 4 - successes} if successes < 4 else {}
    stats = dict(n=4, successes=successes, success_rate=successes / 4, failures_by_reason=failures)
    path.joinpath("report.json").write_text(json.dumps(dict(per_task={"open_drawer": stats}, episodes=4,
                                                            mean_success_rate=successes / 4, collisions="check")))
    return str(path)


def test_labels_with_commas_and_the_older_form(tmp_path, capsys):
    a, b = fake_run(tmp_path / "a", 4), fake_run(tmp_path / "b", 1)
    assert compare.main([a, b, "--label", "PolarNet, 3 tasks", "--label", "noop"]) == 0
    header = capsys.readouterr().out.splitlines()[0]
    assert header == "| task | PolarNet, 3 tasks | noop |"
    assert compare.main([a, b, "--labels", "x,y"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "| task | x | y |"
    assert "| open_drawer | 100 % (4/4) | 25 % (1/4); max_steps 3 |" in out
    assert compare.main([a, b]) == 0 and capsys.readouterr().out.splitlines()[0] == "| task | a | b |"


def test_label_count_and_mixed_forms_are_one_line_errors(tmp_path, capsys):
    a, b = fake_run(tmp_path / "a", 4), fake_run(tmp_path / "b", 1)
    assert compare.main([a, b, "--label", "only one"]) == 2
    assert "1 labels for 2 runs" in capsys.readouterr().err
    assert compare.main([a, b, "--label", "x", "--labels", "y,z"]) == 2
    err = capsys.readouterr().err
    assert "not both" in err and err.strip().count("\n") == 0
