"""One evaluation episode, as PolarNet's evaluation runs it (reference §4, spec §1.8).

At most ``max_steps`` keysteps. Each step: observe (render) if the agent needs it, ask for an
action, reach the pose with collision-checked planning keeping the previous gripper state (if no
collision-free path exists, retry ignoring collisions, counted; an expert's straight-line move with no
continuous IK is reached in joint space instead, counted), re-try the move while it ends more
than 5 cm away, then actuate the gripper if the requested state differs. Success at any moment ends
the episode; a target outside the workspace or a planning failure ends it as a failure.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from polarnet_ms.data.episode import TABLE_TOP_Z
from polarnet_ms.planning.executor import ArmExecutor, PlanningError, planner_rng
from polarnet_ms.sim.base_env import WORKSPACE_X, WORKSPACE_Y

# RLBench's action check: the workspace extent + 0.2 m in x and y, z from the table up to 1 m above.
ACTION_X = (WORKSPACE_X[0] - 0.2, WORKSPACE_X[1] + 0.2)
ACTION_Y = (WORKSPACE_Y[0] - 0.2, WORKSPACE_Y[1] + 0.2)
ACTION_Z = (TABLE_TOP_Z, TABLE_TOP_Z + 1.0)
SETTLE_STEPS = 2           # control steps (10 physics steps) before the final success check
REACHED_TOLERANCE = 0.05   # m: PolarNet re-tries a move that ends farther than this from its target


@dataclass(frozen=True)
class EpisodeConfig:
    max_steps: int = 25
    max_tries: int = 10            # PolarNet's Mover: attempts per step while > 5 cm off
    cameras: tuple[str, ...] = ("left_shoulder", "right_shoulder", "wrist", "front")
    camera_perturb: float = 0.0    # PolarNet robustness factor F: +-F cm, +-5F deg on static cameras
    instruction: str = "random"    # "random" paraphrase per episode (PolarNet) or "first" (PerAct)


def episode_instruction(instructions: list[str], seed: int, how: str) -> str:
    return instructions[0] if how == "first" else instructions[int(np.random.default_rng([seed, 5]).integers(len(instructions)))]


def _inside_workspace(p: np.ndarray) -> bool:
    return ACTION_X[0] <= p[0] <= ACTION_X[1] and ACTION_Y[0] <= p[1] <= ACTION_Y[1] and ACTION_Z[0] <= p[2] <= ACTION_Z[1]


def run_episode(env, agent, task: str, seed: int, cfg: EpisodeConfig) -> dict:
    """Returns a result row: success, reason, keysteps used, retries, and time per component (s)."""
    base = env.unwrapped
    clock = dict(policy=0.0, planning=0.0, simulation=0.0, rendering=0.0)
    start = time.perf_counter()
    env.reset(seed=seed)
    if cfg.camera_perturb:
        base.perturb_static_cameras(np.random.default_rng([seed, 4]), cfg.camera_perturb)
    instruction = episode_instruction(type(base).instructions(base.variation), seed, cfg.instruction)
    agent.reset(env, task, instruction)
    executor = ArmExecutor(env, planner_rng(seed))
    clock["simulation"] += time.perf_counter() - start
    reason, steps, collision_retries, move_retries, linear_fallbacks = "max_steps", 0, 0, 0, 0
    for steps in range(1, cfg.max_steps + 1):
        keystep = None
        if agent.needs_observation:
            t = time.perf_counter()
            keystep = base.capture(1.0 if executor.gripper_target > 0.95 else 0.0, cameras=cfg.cameras)
            clock["rendering"] += time.perf_counter() - t
        t = time.perf_counter()
        action = agent.act(env, keystep, steps - 1)
        clock["policy"] += time.perf_counter() - t
        if action is None:
            reason = "agent_stopped"
            break
        if not _inside_workspace(np.asarray(action.pose.p)):
            reason = "invalid_action"
            break
        try:
            for attempt in range(cfg.max_tries):
                ignore = action.ignore_collisions
                try:
                    report = executor.move_to(action.pose, ignore, action.linear, stop_on_success=True)
                except PlanningError as exc:
                    if exc.reason == "linear":  # no continuous straight-line IK: reach the pose in joint space
                        linear_fallbacks += 1
                        report = executor.move_to(action.pose, ignore, False, stop_on_success=True)
                    elif ignore:
                        raise
                    else:
                        collision_retries += 1
                        report = executor.move_to(action.pose, True, action.linear, stop_on_success=True)
                clock["planning"] += (report.timings_ms["plan"] + report.timings_ms["timing"]) / 1e3
                clock["simulation"] += report.timings_ms["execute"] / 1e3
                if executor.success_seen or report.tcp_error <= REACHED_TOLERANCE:
                    break
                move_retries += 1
        except PlanningError as exc:
            reason = f"planning_{exc.reason}"
            break
        if executor.success_seen:
            break
        if action.gripper is not None and abs(action.gripper - executor.gripper_target) > 1e-6:
            t = time.perf_counter()
            executor.actuate_gripper(action.gripper)
            clock["simulation"] += time.perf_counter() - t
        if executor.success_seen:
            break
    if not executor.success_seen:  # RLBench: a few more physics steps before judging
        t = time.perf_counter()
        for _ in range(SETTLE_STEPS):
            executor.step(executor.qpos())
        clock["simulation"] += time.perf_counter() - t
    success = executor.success_seen
    return dict(task=task, seed=seed, variation=base.variation, instruction=instruction, success=success,
                reason="success" if success else reason, keysteps=steps, collision_retries=collision_retries,
                move_retries=move_retries, linear_fallbacks=linear_fallbacks, wall_s=time.perf_counter() - start,
                time_s={k: round(v, 4) for k, v in clock.items()})
