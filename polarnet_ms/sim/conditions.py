"""Success conditions with RLBench's semantics (spec §1.4), as small reusable objects.

A condition is built in a task's ``init_episode`` (so it can remember initial joint values) and
called with no arguments; it returns whether it holds now. Stateful sets (ordered) keep their
progress for the episode, as RLBench's ``ConditionSet(order_matters=True)`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import sapien
import sapien.physx as physx

from polarnet_ms.planning.collision import coal_transform, body_shapes


class Condition:
    def __call__(self) -> bool:
        raise NotImplementedError


class JointMoved(Condition):
    """|q_joint(now) - q_joint(at construction)| > threshold (metres or radians)."""

    def __init__(self, articulation, joint_index: int, threshold: float):
        self.articulation, self.joint_index, self.threshold = articulation, joint_index, threshold
        self.initial = self._q()

    def _q(self) -> float:
        return float(self.articulation.get_qpos()[0, self.joint_index])

    def __call__(self) -> bool:
        return abs(self._q() - self.initial) > self.threshold


@dataclass
class Volume:
    """A detection volume (RLBench proximity sensor): a box or a z-aligned cylinder, posed in the world.

    ``half_size`` for a box (3,), or ``radius`` + ``half_height`` for a cylinder; the volume is
    centred on ``pose``.
    """
    pose: sapien.Pose
    half_size: tuple[float, float, float] | None = None
    radius: float | None = None
    half_height: float | None = None

    def geometry(self):
        if self.half_size is not None:
            return coal.Box(*[float(2 * h) for h in self.half_size])
        return coal.Cylinder(float(self.radius), float(2 * self.half_height))


class DetectedIn(Condition):
    """Some part of ``actor``'s collision geometry overlaps ``volume`` (optionally negated)."""

    def __init__(self, actor, volume: Volume, negated: bool = False):
        self.actor, self.volume, self.negated = actor, volume, negated
        self._volume = coal.CollisionObject(volume.geometry(), coal_transform(volume.pose))
        component = actor._objs[0].entity.find_component_by_type(physx.PhysxRigidBaseComponent)
        self._parts = [(coal.CollisionObject(g, coal.Transform3s()), local) for g, local in body_shapes(component)]
        self._entity = actor._objs[0].entity

    def __call__(self) -> bool:
        pose = self._entity.pose
        hit = False
        for obj, local in self._parts:
            obj.setTransform(coal_transform(pose * local))
            if coal.collide(obj, self._volume, coal.CollisionRequest(), coal.CollisionResult()):
                hit = True
                break
        return hit != self.negated


class NothingGrasped(Condition):
    """No object in ``objects`` is held between the fingers."""

    def __init__(self, agent, objects: list):
        self.agent, self.objects = agent, objects

    def __call__(self) -> bool:
        return not any(bool(self.agent.is_grasping(obj)[0]) for obj in self.objects)


class ConditionSet(Condition):
    """All conditions hold at once; with ``order_matters`` they are credited one by one, in order,
    and credit persists for the episode (condition k counts only once 0..k-1 have been credited)."""

    def __init__(self, conditions: list[Condition], order_matters: bool = False):
        self.conditions, self.order_matters = conditions, order_matters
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

    def __call__(self) -> bool:
        return any(c() for c in self.conditions)

