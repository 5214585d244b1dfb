"""The evaluator's action execution: RLBench's linear-first planning, the collision-mode fallback order,
and one code path for every agent that hands the harness poses."""

import numpy as np
import sapien

from eval import harness
from eval.agents import ExpertAgent, NoopAgent
from polarnet_ms.planning.executor import ArmExecutor, PlanningError, planner_rng


def _deviation_from_segment(executor, path, a, b) -> float:
    """Largest distance (m) of the path's TCP positions from the segment a-b."""
    d = (b - a) / np.linalg.norm(b - a)
    worst = 0.0
    for q in path:
        p = executor.kin.tcp_pose(q).p - a
        worst = max(worst, float(np.linalg.norm(p - np.dot(p, d) * d)))
    return worst


def test_linear_first_moves_the_hand_straight(make_env):
    """A 30 cm sideways move with a wrist turn: a joint-space move would curve the hand through space;
    the executed linear-first plan keeps it on the segment (RLBench's get_path tries the line first)."""
    env = make_env("open_drawer")
    env.reset(seed=11)
    executor = ArmExecutor(env, planner_rng(11))
    start = executor.kin.tcp_pose(executor.qpos())
    turn = sapien.Pose(q=[np.cos(0.25), 0.0, 0.0, np.sin(0.25)])           # 0.5 rad about world z
    target = sapien.Pose(p=start.p + [0.0, 0.3, -0.1], q=(turn * sapien.Pose(q=start.q)).q)
    linear, name = executor.plan(target, ignore_collisions=True, linear_first=True)
    joint, _ = executor.plan(target, ignore_collisions=True)
    dense = np.linspace(joint[0], joint[-1], 30)
    assert name == "linear"
    assert _deviation_from_segment(executor, linear, start.p, target.p) < 0.003
    assert _deviation_from_segment(executor, dense, start.p, target.p) > 0.01
    report, retried, _ = harness.reach_pose(executor, target, "check")
    assert report.planner == "linear" and retried == 0 and report.tcp_error < 0.02


class _RecordingExecutor:
    """Stands in for ArmExecutor.move_to: fails checked moves when told to, records every call."""

    def __init__(self, checked_fails: bool):
        self.calls, self.checked_fails = [], checked_fails

    def move_to(self, pose, ignore_collisions, linear=False, stop_on_success=False, linear_first=False):
        self.calls.append((ignore_collisions, linear, linear_first))
        if self.checked_fails and not ignore_collisions:
            raise PlanningError("plan", "blocked")
        return "report"


def test_check_mode_plans_checked_then_once_more_unchecked():
    ok = _RecordingExecutor(checked_fails=False)
    assert harness.reach_pose(ok, None, "check") == ("report", 0, 0)
    assert ok.calls == [(False, False, True)]
    blocked = _RecordingExecutor(checked_fails=True)
    assert harness.reach_pose(blocked, None, "check") == ("report", 1, 0)
    assert blocked.calls == [(False, False, True), (True, False, True)]
    ignore = _RecordingExecutor(checked_fails=True)
    assert harness.reach_pose(ignore, None, "ignore") == ("report", 0, 0)
    assert ignore.calls == [(True, False, True)]


def test_expert_and_checkpoint_actions_take_one_path(make_env, monkeypatch):
    """The pose-only expert and a pose-only agent (noop, as a checkpoint's actions) both move through
    reach_pose; the scripted expert through its own flags."""
    calls = {"reach": 0, "scripted": 0}
    real_reach, real_scripted = harness.reach_pose, harness.scripted_move

    def counting(name, fn):
        def wrapped(*args):
            calls[name] += 1
            return fn(*args)
        return wrapped

    monkeypatch.setattr(harness, "reach_pose", counting("reach", real_reach))
    monkeypatch.setattr(harness, "scripted_move", counting("scripted", real_scripted))
    env = make_env("open_drawer")
    cfg = harness.EpisodeConfig(max_steps=3)
    row = harness.run_episode(env, ExpertAgent(), "open_drawer", 1_000_001, cfg)
    assert row["success"] and calls == {"reach": row["keysteps"], "scripted": 0}
    harness.run_episode(env, NoopAgent(), "open_drawer", 1_000_001, cfg)
    assert calls["reach"] == row["keysteps"] + 3 and calls["scripted"] == 0
    harness.run_episode(env, ExpertAgent(scripted=True), "open_drawer", 1_000_001, cfg)
    assert calls["scripted"] >= 3


def test_a_reset_with_no_feasible_placement_is_recorded_not_blamed(make_env, monkeypatch):
    from eval.report import summarise
    from polarnet_ms.sim import base_env

    env = make_env("open_drawer")
    monkeypatch.setattr(base_env, "waypoints_reachable", lambda *a, **k: False)
    row = harness.run_episode(env, ExpertAgent(), "open_drawer", 1_000_003, harness.EpisodeConfig())
    assert env.unwrapped.placement_attempts == base_env.PLACEMENT_TRIES and not env.unwrapped.reset_feasible
    assert row["reason"] == "reset_infeasible" and not row["success"] and row["keysteps"] == 0
    monkeypatch.undo()
    ok = harness.run_episode(env, ExpertAgent(), "open_drawer", 1_000_001, harness.EpisodeConfig())
    summary = summarise([row, ok], ["open_drawer"])["per_task"]["open_drawer"]
    assert summary["reset_infeasible"] == 1 and summary["success_rate"] == 0.5
    assert summary["success_rate_feasible"] == 1.0
