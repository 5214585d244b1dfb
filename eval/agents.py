"""What chooses the next keystep action in an evaluation episode.

An agent returns an :class:`Action` -- PerAct's 9 numbers: a world TCP pose to reach, a gripper setting
after it, and whether the move may ignore collisions -- or None to stop. ``expert`` hands the harness
the task's scripted waypoints as exactly what a policy can say: pose, gripper state and each waypoint's
ignore-collisions flag, never its straight-line flag (the ceiling a policy is compared with);
``expert-scripted`` keeps both flags (how the demos were made: it measures the data); ``noop`` keeps the
gripper where it is (the floor); a PolarNet checkpoint acts from observations; ``package.module:factory``
is a policy of the user's own (:class:`PolicyAgent`, docs/POLICIES.md).

The contract every agent keeps: ``needs_observation`` (bool: render a :class:`Keystep` before each
``act``), ``cameras`` (optional: which of the four to render), ``reset(env, task, instruction)`` at the
start of an episode, ``act(env, keystep, step)`` -> the next action or None to stop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from polarnet_ms.data.episode import Keystep


@dataclass
class Action:
    pose: sapien.Pose                  # world TCP target (SAPIEN wxyz inside)
    gripper: float | None = None       # open amount to actuate to after arriving; None keeps it
    ignore_collisions: bool = False    # plan this move without collision checks (any agent; PerAct's 9th number)
    scripted: bool = False             # an expert-scripted move: its declared planner flags apply
    linear: bool = False               # (scripted only) a straight line or nothing


IGNORE_COLLISIONS_THRESHOLD = 0.5      # a policy's 9th number above this sets the flag


def action_from_policy(a) -> Action:
    """A policy's output -> Action: ``[x, y, z, qx, qy, qz, qw, open]`` (checkpoints without the flag:
    collisions checked) or ``[..., open, ignore_collisions]`` (a probability or 0/1 flag, > 0.5 = ignore)."""
    a = np.asarray(a, dtype=np.float64).ravel()
    if len(a) not in (8, 9):
        raise ValueError(f"a policy action has 8 or 9 numbers, got {len(a)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"a policy action must be finite, got {a.tolist()}")
    quat = a[3:7]
    if np.linalg.norm(quat) < 1e-9:
        raise ValueError(f"a policy action's quaternion (numbers 4-7, xyzw) is zero: {a.tolist()}")
    x, y, z, w = quat / np.linalg.norm(quat)
    ignore = len(a) == 9 and bool(a[8] > IGNORE_COLLISIONS_THRESHOLD)
    return Action(sapien.Pose(p=a[:3], q=[w, x, y, z]), gripper=1.0 if a[7] > 0.5 else 0.0, ignore_collisions=ignore)


class ExpertAgent:
    needs_observation = False

    def __init__(self, scripted: bool = False):
        self.scripted = scripted

    def reset(self, env, task: str, instruction: str) -> None:
        self._waypoints = env.unwrapped.expert()

    def act(self, env, keystep: Keystep | None, step: int) -> Action | None:
        wp = next(self._waypoints, None)
        if wp is None:
            return None
        if self.scripted:
            return Action(wp.pose, wp.gripper, wp.ignore_collisions, scripted=True, linear=wp.linear)
        return Action(wp.pose, wp.gripper, wp.ignore_collisions)


class NoopAgent:
    needs_observation = False

    def reset(self, env, task: str, instruction: str) -> None:
        pass

    def act(self, env, keystep: Keystep | None, step: int) -> Action | None:
        return Action(env.unwrapped.agent.tcp.pose.sp)


class PolarNetAgent:
    """A checkpoint's policy: keystep observation -> ``[x, y, z, qx, qy, qz, qw, open(, ignore_collisions)]``."""
    needs_observation = True

    def __init__(self, checkpoint: str, cameras: tuple[str, ...] | None = None):
        from dataclasses import replace

        from polarnet_ms.policy import PolarNetPolicy

        self.policy = PolarNetPolicy.from_checkpoint(checkpoint, device="cpu")
        if cameras:
            self.policy.pc = replace(self.policy.pc, cameras=tuple(cameras))
        self.cameras = self.policy.pc.cameras

    def reset(self, env, task: str, instruction: str) -> None:
        self.task, self.instruction = task, instruction

    def act(self, env, keystep: Keystep | None, step: int) -> Action | None:
        return action_from_policy(self.policy.act(keystep, self.instruction, step, task=self.task))


class PolicyAgent:
    """A user's policy (``--ckpt package.module:factory``) kept as written: its ``act`` may return PerAct's
    8 or 9 numbers (converted by :func:`action_from_policy`), an :class:`Action`, or None to stop."""

    def __init__(self, policy):
        self.policy = policy
        self.needs_observation = bool(getattr(policy, "needs_observation", True))
        cameras = getattr(policy, "cameras", None)
        if cameras is not None:
            self.cameras = tuple(cameras)

    def reset(self, env, task: str, instruction: str) -> None:
        self.policy.reset(env, task, instruction)

    def act(self, env, keystep: Keystep | None, step: int) -> Action | None:
        out = self.policy.act(env, keystep, step)
        if out is None or isinstance(out, Action):
            return out
        return action_from_policy(out)


BUILTIN_AGENTS = ("expert", "expert-scripted", "noop")


def make_agent(spec: str, cameras: tuple[str, ...] | None = None):
    if spec in ("expert", "expert-scripted"):
        return ExpertAgent(scripted=spec == "expert-scripted")
    if spec == "noop":
        return NoopAgent()
    from eval.user_policy import is_policy_spec, load_policy

    if is_policy_spec(spec):
        return PolicyAgent(load_policy(spec))
    return PolarNetAgent(spec, cameras)
