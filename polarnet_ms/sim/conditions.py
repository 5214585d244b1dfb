"""Success conditions with RLBench's semantics (`rlbench/backend/conditions.py`), as small reusable objects.

A condition is built in a task's ``init_episode`` and called with no arguments; it returns whether it
holds now. Conditions that compare with the initial state (joint values) take it in ``start()``, which
the environment calls once the scene has settled after the reset, before the first action. Stateful sets
(ordered) keep their
progress for the episode, as RLBench's ``ConditionSet(order_matters=True)`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import sapien

from polarnet_ms.coal_shapes import body_shapes, coal_box, coal_cylinder, coal_transform
from polarnet_ms.maniskill_structs import rigid_body

from .hand import grasping
from .poses import task_local


class Condition:
    def start(self) -> None:
        """The scene has settled and the episode begins: remember what "initially" means."""

    def __call__(self) -> bool:
        raise NotImplementedError


class JointMoved(Condition):
    """|q_joint(now) - q_joint(at construction)| > threshold (metres or radians)."""

    def __init__(self, articulation, joint_index: int, threshold: float):
        self.articulation, self.joint_index, self.threshold = articulation, joint_index, threshold
        self.start()

    def start(self) -> None:
        self.initial = self._q()

    def _q(self) -> float:
        return float(self.articulation.get_qpos()[0, self.joint_index])

    def __call__(self) -> bool:
        return abs(self._q() - self.initial) > self.threshold


@dataclass
class Volume:
    """A detection volume (RLBench proximity sensor): a box or a z-aligned cylinder.

    ``half_size`` for a box (3,), or ``radius`` + ``half_height`` for a cylinder; the volume is
    centred on ``pose``: a world pose, or one relative to ``link`` (a ManiSkill link the sensor moves
    with, as RLBench parents sensors to drawers).
    """
    pose: sapien.Pose
    half_size: tuple[float, float, float] | None = None
    radius: float | None = None
    half_height: float | None = None
    link: object = None

    def world_pose(self) -> sapien.Pose:
        return self.pose if self.link is None else self.link.pose.sp * self.pose

    def geometry(self):
        if self.half_size is not None:
            return coal_box(self.half_size)
        return coal_cylinder(self.radius, self.half_height)


class DetectedIn(Condition):
    """Some part of ``actor``'s collision geometry overlaps ``volume`` (optionally negated)."""

    def __init__(self, actor, volume: Volume, negated: bool = False):
        """``actor``: a ManiSkill Actor or Link (its first PhysX rigid body is tested)."""
        self.actor, self.volume, self.negated = actor, volume, negated
        self._volume = coal.CollisionObject(volume.geometry(), coal_transform(volume.world_pose()))
        component = rigid_body(actor)
        self._parts = [(coal.CollisionObject(g, coal.Transform3s()), local) for g, local in body_shapes(component)]
        self._entity = component.entity

    def __call__(self) -> bool:
        if self.volume.link is not None:
            self._volume.setTransform(coal_transform(self.volume.world_pose()))
        pose = self._entity.pose
        hit = False
        for obj, local in self._parts:
            obj.setTransform(coal_transform(pose * local))
            if coal.collide(obj, self._volume, coal.CollisionRequest(), coal.CollisionResult()):
                hit = True
                break
        return hit != self.negated


class DetectedSeveral(Condition):
    """RLBench's ``DetectedSeveralCondition``: at least ``n`` of ``actors`` are detected in ``volume``."""

    def __init__(self, actors: list, volume: Volume, n: int):
        self.detectors, self.n = [DetectedIn(a, volume) for a in actors], n

    def __call__(self) -> bool:
        return sum(d() for d in self.detectors) >= self.n


class NothingGrasped(Condition):
    """No object in ``objects`` is held between the fingers."""

    def __init__(self, agent, objects: list):
        self.agent, self.objects = agent, objects

    def __call__(self) -> bool:
        return not any(grasping(self.agent, obj) for obj in self.objects)


class ConditionSet(Condition):
    """All conditions hold at once; with ``order_matters`` they are credited one by one, in order,
    and credit persists for the episode (condition k counts only once 0..k-1 have been credited)."""

    def __init__(self, conditions: list[Condition], order_matters: bool = False):
        self.conditions, self.order_matters = conditions, order_matters
        self.credited = 0

    def start(self) -> None:
        for c in self.conditions:
            c.start()
        self.credited = 0

    def __call__(self) -> bool:
        if not self.order_matters:
            return all(c() for c in self.conditions)
        while self.credited < len(self.conditions) and self.conditions[self.credited]():
            self.credited += 1
        return self.credited == len(self.conditions)


class AnyOf(Condition):
    """RLBench's ``OrConditions``: any one condition holds."""

    def __init__(self, conditions: list[Condition]):
        self.conditions = conditions

    def start(self) -> None:
        for c in self.conditions:
            c.start()

    def __call__(self) -> bool:
        return any(c() for c in self.conditions)


def sensor_box(task_pose: sapien.Pose, xy, edge_xy, z0: float, height: float) -> Volume:
    """RLBench's box proximity sensor: footprint ``edge_xy`` centred at task (x, y), detecting from
    task height ``z0`` up ``height`` metres."""
    centre = task_local(task_pose, (xy[0], xy[1], z0 + height / 2))
    return Volume(centre, half_size=(edge_xy[0] / 2, edge_xy[1] / 2, height / 2))
