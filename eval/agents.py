"""What chooses the next keystep action in an evaluation episode.

An agent returns an :class:`Action` (a world TCP pose to reach, then a gripper setting) or None to
stop. ``expert`` hands the harness the task's scripted waypoints as poses and gripper states only,
exactly what a checkpoint hands it (the ceiling a policy is compared with); ``expert-scripted`` keeps
the waypoints' straight-line and collision flags (how the demos were made: it measures the data);
``noop`` keeps the gripper where it is (the floor); a PolarNet checkpoint acts from observations.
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
    scripted: bool = False             # an expert-scripted move: the two flags below apply
    ignore_collisions: bool = False
    linear: bool = False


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
            return Action(wp.pose, wp.gripper, True, wp.ignore_collisions, wp.linear)
        return Action(wp.pose, wp.gripper)


class NoopAgent:
    needs_observation = False

    def reset(self, env, task: str, instruction: str) -> None:
        pass

    def act(self, env, keystep: Keystep | None, step: int) -> Action | None:
        return Action(env.unwrapped.agent.tcp.pose.sp)


class PolarNetAgent:
    """A checkpoint's policy: keystep observation -> ``[x, y, z, qx, qy, qz, qw, open]``."""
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
        a = self.policy.act(keystep, self.instruction, step, task=self.task)
        quat = np.asarray(a[3:7], dtype=np.float64)
        x, y, z, w = quat / np.linalg.norm(quat)
        return Action(sapien.Pose(p=a[:3], q=[w, x, y, z]), gripper=1.0 if a[7] > 0.5 else 0.0)


BUILTIN_AGENTS = ("expert", "expert-scripted", "noop")


def make_agent(spec: str, cameras: tuple[str, ...] | None = None):
    if spec in ("expert", "expert-scripted"):
        return ExpertAgent(scripted=spec == "expert-scripted")
    if spec == "noop":
        return NoopAgent()
    return PolarNetAgent(spec, cameras)
