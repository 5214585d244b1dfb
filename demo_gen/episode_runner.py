"""Run one scripted-expert episode and turn it into an :class:`EpisodeRecord` (or a failure reason)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from polarnet_ms.data.dataset import EpisodeRecord
from polarnet_ms.data.episode import Episode
from polarnet_ms.data.keysteps import discover_keysteps, match_waypoints, waypoint_of_keysteps
from polarnet_ms.planning.executor import ArmExecutor, PlanningError, planner_rng
from polarnet_ms.sim.spawn import BoundaryError

from .recorder import TrajectoryRecorder

EXTRA_STEPS = 2  # RLBench runs 10 physics steps (0.5 s) when unsuccessful after the last waypoint: 2 control steps x 5


@dataclass
class DemoResult:
    seed: int
    variation: int
    success: bool
    reason: str                          # "ok" or the failure kind
    record: EpisodeRecord | None = None
    stats: dict = field(default_factory=dict)


def run_demo(env: TrajectoryRecorder, task: str, seed: int, variation: int | None) -> DemoResult:
    base = env.unwrapped
    t0 = time.perf_counter()
    try:
        env.reset(seed=seed, options={} if variation is None else {"variation": variation})
    except BoundaryError:
        return DemoResult(seed, -1 if variation is None else variation, False, "spawn_boundary")
    if not base.reset_feasible:
        return DemoResult(seed, base.variation, False, "reset_infeasible",
                          stats=dict(placement_attempts=base.placement_attempts))
    executor = ArmExecutor(env, planner_rng(seed))
    waypoint_frames, motion_ends, settled_frames, planning_ms, planners = [], [], [], 0.0, []
    reached = []  # the waypoints executed, in order
    # RLBench's arm tracks its path exactly and it records no frames while the gripper actuates;
    # our PD-driven arm settles for a few steps at each goal. Both kinds of frames are hidden from
    # keystep discovery, which otherwise sees extra "stops".
    hidden: set[int] = set()
    reason = "ok"
    try:
        for waypoint in base.expert():
            report = executor.execute_waypoint(waypoint)
            arrival = len(env.actions) - report.gripper_steps
            hidden.update(range(arrival - report.settle_steps + 1, arrival))   # PD settling at the goal
            hidden.update(range(arrival + 1, len(env.actions)))                # gripper actuation
            waypoint_frames.append(arrival)
            motion_ends.append(arrival - report.settle_steps)
            settled_frames.append(len(env.actions))
            reached.append(waypoint)
            planning_ms += report.timings_ms["plan"] + report.timings_ms["timing"]
            planners.append(report.planner)
    except PlanningError as exc:
        reason = f"planning_{exc.reason}"
    if reason == "ok" and not env.success[-1]:
        for _ in range(EXTRA_STEPS):
            executor.step(executor.qpos())
        if not env.success[-1]:
            reason = "not_successful"
    t1 = time.perf_counter()
    stats = dict(steps=len(env.actions), motion_s=t1 - t0, planning_ms=planning_ms, planners=planners,
                 waypoints=len(waypoint_frames), placement_attempts=base.placement_attempts)
    if reason != "ok":
        return DemoResult(seed, base.variation, False, reason, stats=stats)

    observed = np.array([f for f in range(len(env.gripper_open)) if f not in hidden])
    found = discover_keysteps(np.asarray(env.joint_velocities)[observed], np.asarray(env.gripper_open)[observed])
    keys = [int(observed[i]) for i in found]
    check = match_waypoints(keys, motion_ends, settled_frames)
    targets = [None] + [reached[i] for i in waypoint_of_keysteps(keys, motion_ends, settled_frames)[1:]]
    anchors = [wp.anchor if wp is not None else "" for wp in targets]
    anchor_poses = np.full((len(keys), 7), np.nan)
    keysteps = []
    capture_ms = []
    for j, frame in enumerate(keys):
        base.set_state_dict({k: _as_tensor(v) for k, v in env.state_at(frame).items()})
        if j + 1 < len(keys) and anchors[j + 1]:
            anchor_poses[j + 1] = base.entity_pose(anchors[j + 1])   # the scene the policy sees at keystep j
        tc = time.perf_counter()
        keystep = base.capture(env.gripper_open[frame], frame=frame)
        keystep.ignore_collisions = float(targets[j] is not None and targets[j].ignore_collisions)
        keysteps.append(keystep)
        capture_ms.append((time.perf_counter() - tc) * 1e3)
    stats.update(capture_ms=capture_ms, keysteps=len(keys), keystep_check=check, total_s=time.perf_counter() - t0)
    episode = Episode(task=task, variation=base.variation, seed=seed,
                      instructions=type(base).instructions(base.variation), keysteps=keysteps)
    record = EpisodeRecord(episode=episode, actions=np.stack(env.actions), env_states=env.stacked_states(),
                           success=np.asarray(env.success), waypoint_frames=waypoint_frames,
                           waypoint_names=[wp.name for wp in reached],
                           keystep_waypoints=[wp.name if wp is not None else "" for wp in targets],
                           keystep_anchors=anchors, anchor_poses=anchor_poses,
                           info=dict(task=task, keystep_check=check, planners=planners,
                                     placement_attempts=base.placement_attempts))
    return DemoResult(seed, base.variation, True, "ok", record, stats)


def _as_tensor(tree):
    if isinstance(tree, dict):
        return {k: _as_tensor(v) for k, v in tree.items()}
    return torch.from_numpy(np.asarray(tree))
