"""A policy of one's own through ``python -m eval.mtmv --ckpt module:factory``: the example in
docs/examples runs unchanged, and a bad module, factory or policy is a one-line error."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval.agents import PolicyAgent, action_from_policy
from eval.user_policy import PolicySpecError, is_policy_spec, load_policy

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "docs" / "examples"


def mtmv(*args, pythonpath=EXAMPLES):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(pythonpath), str(ROOT)]))
    return subprocess.run([sys.executable, "-m", "eval.mtmv", *map(str, args)], capture_output=True, text=True,
                          timeout=900, cwd=ROOT, env=env)


def test_the_example_policy_runs_through_the_evaluator_unchanged(tmp_path):
    out = tmp_path / "mine"
    run = mtmv("--ckpt", "my_policy:make_policy", "--tasks", "open_drawer", "--episodes", 2, "--workers", 1,
               "--out", out)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert [r["seed"] for r in sorted(rows, key=lambda r: r["index"])] == [1_000_000, 1_000_001]
    for row in rows:
        # two actions reached (half-way, then close in place), then act() returned None
        assert row["reason"] == "agent_stopped" and row["keysteps"] == 3
        assert sum(row["moves"].values()) == 2 and row["time_s"]["rendering"] > 0
    report = json.loads((out / "report.json").read_text())
    assert report["errors"] == 0 and report["per_task"]["open_drawer"]["n"] == 2
    assert report["run"]["config"]["agent"] == "my_policy:make_policy"
    assert len(report["run"]["config"]["checkpoint_sha256"]) == 64   # the module's source, checked on resume
    import torch

    build = report["run"]["provenance"]["torch"]   # which torch build ran the evaluation
    assert build["version"] == torch.__version__ and build["cuda"] == torch.version.cuda
    assert report["run"]["provenance"]["versions"]["torch-cuda"] == (torch.version.cuda or "none (CPU-only build)")


@pytest.fixture()
def user_modules(tmp_path, monkeypatch):
    (tmp_path / "bad_policies.py").write_text(
        "class NoAct:\n    def reset(self, env, task, instruction):\n        pass\n"
        "def no_act():\n    return NoAct()\n"
        "def needs_args(size):\n    return None\n"
        "NOT_CALLABLE = 3\n")
    (tmp_path / "broken_policy.py").write_text("import no_such_dependency_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("spec, message", [
    ("no_such_module_xyz:make", "cannot import no_such_module_xyz (ModuleNotFoundError"),
    ("broken_policy:make",
     "cannot import broken_policy (ModuleNotFoundError: No module named 'no_such_dependency_xyz')"),
    ("bad_policies:missing", "bad_policies has no missing"),
    ("bad_policies:NOT_CALLABLE", "NOT_CALLABLE is a int, not a function"),
    ("bad_policies:needs_args", "needs_args() raised TypeError"),
    ("bad_policies:no_act", "returned a NoAct without act()"),
])
def test_a_bad_policy_spec_says_what_to_do(user_modules, spec, message):
    assert is_policy_spec(spec)
    with pytest.raises(PolicySpecError) as err:
        load_policy(spec)
    text = str(err.value)
    assert message in text and "docs/POLICIES.md" in text and "\n" not in text


def test_a_checkpoint_path_is_not_a_policy_spec():
    assert not is_policy_spec("checkpoints/multitask3.pt")
    assert not is_policy_spec("expert") and not is_policy_spec("pkg.mod:")


def test_the_evaluator_refuses_a_bad_spec_in_one_line(tmp_path):
    run = mtmv("--ckpt", "my_policy:no_such_factory", "--tasks", "open_drawer", "--episodes", 1,
               "--out", tmp_path / "x")
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip().count("\n") == 0 and "my_policy has no no_such_factory" in run.stderr
    run = mtmv("--ckpt", "no/such.pt", "--tasks", "open_drawer", "--out", tmp_path / "y")
    assert run.returncode == 2 and "package.module:factory" in run.stderr


class _Numbers:
    needs_observation = False

    def __init__(self, action):
        self.action = action

    def reset(self, env, task, instruction):
        self.started = (task, instruction)

    def act(self, env, keystep, step):
        return self.action


def test_a_policys_numbers_become_the_harness_action():
    agent = PolicyAgent(_Numbers([0.1, 0.2, 0.9, 0, 0, 0, 2.0, 0.7, 1.0]))
    agent.reset(None, "open_drawer", "open the top drawer")
    assert agent.policy.started == ("open_drawer", "open the top drawer") and not agent.needs_observation
    action = agent.act(None, None, 0)
    np.testing.assert_allclose(action.pose.p, [0.1, 0.2, 0.9])
    np.testing.assert_allclose(action.pose.q, [1, 0, 0, 0])      # xyzw (0,0,0,2) normalised -> SAPIEN wxyz
    assert action.gripper == 1.0 and action.ignore_collisions
    assert PolicyAgent(_Numbers(None)).act(None, None, 0) is None
    with pytest.raises(ValueError, match="8 or 9 numbers"):
        PolicyAgent(_Numbers([0.0] * 7)).act(None, None, 0)
    with pytest.raises(ValueError, match="quaternion"):
        action_from_policy([0.1, 0.2, 0.9, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="finite"):
        action_from_policy([np.nan, 0.2, 0.9, 0, 0, 0, 1, 1])
