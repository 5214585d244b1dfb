"""The evaluator's action execution: RLBench's linear-first planning, the collision-mode fallback order,
and one code path for every agent that hands the harness poses."""

import gymnasium as gym
import numpy as np
import pytest
import sapien

from eval import harness
from eval.agents import Action, ExpertAgent, NoopAgent, action_from_policy
from polarnet_ms.planning.executor import ArmExecutor, PlanningError, planner_rng
from polarnet_ms.planning.timing import TimingError
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.waypoints import Waypoint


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
    """Stands in for ArmExecutor.move_to: fails checked moves (or every move) when told to, with
    ``error``; records every call."""

    def __init__(self, checked_fails: bool, error=None, all_fail: bool = False):
        self.calls, self.checked_fails, self.all_fail = [], checked_fails, all_fail
        self.error = error or PlanningError("plan", "blocked")

    def move_to(self, pose, ignore_collisions, linear=False, stop_on_success=False, linear_first=False):
        self.calls.append((ignore_collisions, linear, linear_first))
        if self.all_fail or (self.checked_fails and not ignore_collisions):
            raise self.error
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


def test_a_flagged_move_is_planned_unchecked_in_check_mode():
    """PerAct's 9th number: in check mode the flag plans that move without checks (no retry counted)."""
    flagged = _RecordingExecutor(checked_fails=True)
    assert harness.reach_pose(flagged, None, "check", ignore_collisions=True) == ("report", 0, 0)
    assert flagged.calls == [(True, False, True)]
    unflagged = _RecordingExecutor(checked_fails=False)
    assert harness.reach_pose(unflagged, None, "check", ignore_collisions=False) == ("report", 0, 0)
    assert unflagged.calls == [(False, False, True)]


def test_a_path_toppra_cannot_time_is_a_planning_failure():
    """toppra's failure on the checked path takes the unchecked fallback; on the last resort it ends the
    episode as planning_timing (not an exception out of the evaluator)."""
    untimed = _RecordingExecutor(checked_fails=True, error=TimingError("no feasible parameterisation"))
    assert harness.reach_pose(untimed, None, "check") == ("report", 1, 0)
    assert untimed.calls == [(False, False, True), (True, False, True)]
    for mode, calls in (("check", 2), ("ignore", 1)):
        hopeless = _RecordingExecutor(checked_fails=True, error=TimingError("no feasible"), all_fail=True)
        with pytest.raises(PlanningError) as failure:
            harness.reach_pose(hopeless, None, mode)
        assert failure.value.reason == "timing" and len(hopeless.calls) == calls
    scripted = _RecordingExecutor(checked_fails=True, error=TimingError("no feasible"))
    action = Action(sapien.Pose(), scripted=True)
    assert harness.scripted_move(scripted, action) == ("report", 1, 0)


def test_workspace_bounds_are_strict_as_rlbench():
    inside = np.array([np.mean(harness.ACTION_X), np.mean(harness.ACTION_Y), np.mean(harness.ACTION_Z)])
    assert harness._inside_workspace(inside)
    for axis, bounds in enumerate((harness.ACTION_X, harness.ACTION_Y, harness.ACTION_Z)):
        for bound, inward in ((bounds[0], 1e-6), (bounds[1], -1e-6)):
            p = inside.copy()
            p[axis] = bound
            assert not harness._inside_workspace(p)           # RLBench: minx < x < maxx
            p[axis] = bound + inward
            assert harness._inside_workspace(p)


class _StubEnv:
    """What ExpertAgent reads: ``unwrapped.expert()``."""

    def __init__(self, waypoints):
        self.unwrapped = self
        self._waypoints = waypoints

    def expert(self):
        return iter(self._waypoints)


def test_the_pose_only_expert_says_what_a_policy_can_say():
    """Pose, gripper and ignore-collisions per waypoint; never the straight-line flag. expert-scripted
    keeps both flags."""
    waypoints = [Waypoint(sapien.Pose([0.3, 0, 0.9], TOP_DOWN.q), gripper=0.0, ignore_collisions=True, linear=True),
                 Waypoint(sapien.Pose([0.3, 0, 1.0], TOP_DOWN.q), ignore_collisions=False, linear=True)]
    env = _StubEnv(waypoints)
    agent = ExpertAgent()
    agent.reset(env, "t", "")
    actions = [agent.act(env, None, i) for i in range(3)]
    assert actions[2] is None
    assert [(a.gripper, a.ignore_collisions, a.linear, a.scripted) for a in actions[:2]] == [
        (0.0, True, False, False), (None, False, False, False)]
    scripted = ExpertAgent(scripted=True)
    scripted.reset(env, "t", "")
    assert [(a.ignore_collisions, a.linear, a.scripted) for a in (scripted.act(env, None, i) for i in range(2))] == [
        (True, True, True), (False, True, True)]


def test_policy_actions_of_eight_or_nine_numbers():
    pose = [0.3, 0.1, 0.9, 1.0, 0.0, 0.0, 0.0]                  # xyz, then qx qy qz qw (180 deg about x)
    old = action_from_policy(pose + [1.0])                        # a checkpoint without the flag: checked
    assert not old.ignore_collisions and old.gripper == 1.0 and not old.scripted
    np.testing.assert_allclose(old.pose.q, [0.0, 1.0, 0.0, 0.0])  # SAPIEN's wxyz
    assert action_from_policy(pose + [0.0, 0.7]).ignore_collisions
    assert not action_from_policy(pose + [0.0, 0.3]).ignore_collisions
    assert action_from_policy(pose + [0.0, 0.3]).gripper == 0.0
    with pytest.raises(ValueError, match="8 or 9"):
        action_from_policy(pose)


class _AlwaysSuccess(gym.Wrapper):
    """Reports success at every step and counts the steps: any physics after a failure would flip it."""

    def __init__(self, env):
        super().__init__(env)
        self.steps = 0

    def reset(self, **kwargs):
        self.steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        self.steps += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, dict(info, success=True)


class _OneAction:
    needs_observation = False

    def __init__(self, pose):
        self.pose = pose

    def reset(self, env, task, instruction):
        pass

    def act(self, env, keystep, step):
        return Action(self.pose)


def test_a_failure_ends_the_episode_with_no_more_physics(make_env, monkeypatch):
    """RLBench's InvalidActionError ends the episode where it is: no settle steps that could turn the
    failure into a success."""
    env = _AlwaysSuccess(make_env("open_drawer"))
    on_the_bound = sapien.Pose([np.mean(harness.ACTION_X), 0.0, harness.ACTION_Z[1]], TOP_DOWN.q)
    row = harness.run_episode(env, _OneAction(on_the_bound), "open_drawer", 1_000_001, harness.EpisodeConfig())
    assert (row["success"], row["reason"], row["keysteps"], env.steps) == (False, "invalid_action", 1, 0)

    def no_plan(*args, **kwargs):
        raise PlanningError("ik", "no IK solution")

    monkeypatch.setattr(harness, "reach_pose", no_plan)
    reachable = sapien.Pose([0.3, 0.0, 1.0], TOP_DOWN.q)
    row = harness.run_episode(env, _OneAction(reachable), "open_drawer", 1_000_001, harness.EpisodeConfig())
    assert (row["success"], row["reason"], env.steps) == (False, "planning_ik", 0)
    monkeypatch.undo()
    row = harness.run_episode(env, _OneAction(reachable), "open_drawer", 1_000_001, harness.EpisodeConfig())
    assert row["success"] and env.steps > 0                  # the wrapper does flip an episode that moves


def test_the_pose_only_expert_pushes_through_in_check_mode(make_env):
    """reach_and_drag's drag is flagged: checked, the plan went around the cube (0 % before the flag)."""
    row = harness.run_episode(make_env("reach_and_drag"), ExpertAgent(), "reach_and_drag", 1_000_000,
                              harness.EpisodeConfig(collisions="check"))
    assert row["success"] and row["flagged_moves"] >= 1 and row["collision_retries"] == 0
    assert row["start_blocked"] == 0


def test_expert_and_checkpoint_actions_take_one_path(make_env, monkeypatch):
    """The pose-only expert and a pose-only agent (noop, as a checkpoint's actions) both move through
    reach_pose; the scripted expert through its own flags."""
    calls = {"reach": 0, "scripted": 0}
    real_reach, real_scripted = harness.reach_pose, harness.scripted_move

    def counting(name, fn):
        def wrapped(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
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
