"""Collision world for planning, read from the live SAPIEN scene and checked with coal.

A :class:`CollisionWorld` is a snapshot taken just before a move: every non-robot collision shape
at its current pose (actors, articulation links such as drawers at their current joint values),
the robot's own shapes placed by forward kinematics for any candidate configuration, and objects
held in the gripper, which move with the hand. No hand-kept obstacle lists.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from itertools import combinations
from pathlib import Path

import coal
import numpy as np
import sapien.physx as physx

from polarnet_ms.coal_shapes import body_shapes, coal_transform
from polarnet_ms.maniskill_structs import rigid_body

from .kinematics import PandaKinematics


def _disabled_pairs(srdf: Path) -> set[frozenset[str]]:
    root = ET.parse(srdf).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


class CollisionWorld:
    """Robot-vs-scene and robot self-collision checks for candidate joint configurations."""

    def __init__(self, robot, kin: PandaKinematics, srdf: Path, margin: float = 0.01,
                 held: list = (), ignored: set | None = None, base_link: str = "panda_link0",
                 inflate: bool = False, relaxed: dict | None = None):
        """``held``: components (actors) gripped by the hand, moved with it and not checked against it.
        ``ignored``: rigid components excluded from the obstacles (e.g. touched at the start).
        ``inflate``: the broad phase applies the margin too. coal's manager only hands the narrow phase
        pairs whose bounding boxes overlap, so without it two bodies closer than the margin whose boxes
        do not overlap pass as free; with it the robot's (and held objects') boxes grow by the margin.
        ``relaxed``: component -> the clearance (m) to keep from it instead of ``margin`` (a body already
        closer than the margin where a move starts); these are checked pair by pair."""
        self.kin, self.margin, self.inflate = kin, margin, inflate
        relaxed = relaxed or {}
        links = {link.name: rigid_body(link) for link in robot.get_links()}  # name -> PhysX link component
        robot_components = set(links.values())
        self._link_index = {name: kin.link_names.index(name) for name in links}
        # Robot parts: (link name, coal object, shape pose in link frame)
        self._robot_parts = []
        for name, link in links.items():
            for geom, local in body_shapes(link):
                self._robot_parts.append((name, coal.CollisionObject(geom, coal.Transform3s()), local))
        hand = kin.link_poses(robot.get_qpos()[0].cpu().numpy())[self._link_index["panda_hand"]]
        self._held_parts = []
        for comp in held:
            rel = hand.inv() * comp.entity.pose
            for geom, local in body_shapes(comp):
                self._held_parts.append((coal.CollisionObject(geom, coal.Transform3s()), rel * local))
        # Scene obstacles at their current poses.
        skip = robot_components | set(held) | (ignored or set())
        self.obstacles: list[tuple[coal.CollisionObject, object]] = []
        for entity in robot.scene.sub_scenes[0].entities:
            comp = entity.find_component_by_type(physx.PhysxRigidBaseComponent)
            if comp is None or comp in skip:
                continue
            for geom, local in body_shapes(comp):
                self.obstacles.append((coal.CollisionObject(geom, coal_transform(entity.pose * local)), comp))
        self._scene_manager = coal.DynamicAABBTreeCollisionManager()
        self._relaxed = []  # (coal object, request with that body's own clearance)
        for obj, comp in self.obstacles:
            if comp in relaxed:
                request = coal.CollisionRequest()
                request.security_margin = float(relaxed[comp])
                self._relaxed.append((obj, request))
            else:
                self._scene_manager.registerObject(obj)
        self._scene_manager.setup()
        self._moving = [p for p in self._robot_parts if p[0] != base_link]  # the base rests on the table
        disabled = _disabled_pairs(srdf)
        parents = {j.child_link.name: j.parent_link.name for j in robot.get_joints() if j.parent_link is not None}
        adjacent = {frozenset((c, p)) for c, p in parents.items()}
        names = sorted({p[0] for p in self._robot_parts})
        self._self_pairs = [(a, b) for a, b in combinations(names, 2)
                            if frozenset((a, b)) not in disabled | adjacent]
        self._request = coal.CollisionRequest()
        self._request.security_margin = margin

    def _place_robot(self, q: np.ndarray) -> None:
        poses = self.kin.link_poses(q)
        grow = np.full(3, self.margin) if self.inflate and self.margin > 0 else None
        for name, obj, local in self._robot_parts:
            obj.setTransform(coal_transform(poses[self._link_index[name]] * local))
            obj.computeAABB()  # the broadphase reads AABBs, which setTransform leaves stale
            if grow is not None:
                obj.getAABB().expand(grow)  # in place: every side moves out by the margin
        hand = poses[self._link_index["panda_hand"]]
        for obj, rel in self._held_parts:
            obj.setTransform(coal_transform(hand * rel))
            obj.computeAABB()
            if grow is not None:
                obj.getAABB().expand(grow)

    def _hits_scene(self, obj) -> bool:
        callback = coal.CollisionCallBackDefault()
        callback.data.request.security_margin = self.margin
        self._scene_manager.collide(obj, callback)
        return callback.data.result.isCollision()

    def in_collision(self, q: np.ndarray) -> bool:
        """True if the robot (and anything it holds) at ``q`` touches the scene or itself."""
        self._place_robot(q)
        for _, obj, _ in self._moving:
            if self._hits_scene(obj):
                return True
        for obj, _ in self._held_parts:
            if self._hits_scene(obj):
                return True
        for obstacle, request in self._relaxed:
            for obj in self._scene_parts():
                if coal.collide(obj, obstacle, request, coal.CollisionResult()):
                    return True
        by_link: dict[str, list] = {}
        for name, obj, _ in self._robot_parts:
            by_link.setdefault(name, []).append(obj)
        request = coal.CollisionRequest()  # self-collision: no margin, links sit close together
        for a, b in self._self_pairs:
            for oa in by_link[a]:
                for ob in by_link[b]:
                    if coal.collide(oa, ob, request, coal.CollisionResult()):
                        return True
        return False

    def _scene_parts(self) -> list:
        """The coal objects checked against the scene: the moving robot parts, then held objects."""
        return [obj for _, obj, _ in self._moving] + [obj for obj, _ in self._held_parts]

    def start_contacts(self, q: np.ndarray) -> tuple[set, dict]:
        """Where a move starts: the scene components the robot or what it holds touches (no margin), and
        {component: clearance (m)} for those it does not touch but is closer to than the margin."""
        self._place_robot(q)
        touch, near = coal.CollisionRequest(), coal.CollisionRequest()
        near.security_margin = self.margin
        touched, clearance = set(), {}
        parts = self._scene_parts()
        for obstacle, comp in self.obstacles:
            if comp in touched:
                continue
            for obj in parts:
                if coal.collide(obj, obstacle, touch, coal.CollisionResult()):
                    touched.add(comp)
                    break
                if coal.collide(obj, obstacle, near, coal.CollisionResult()):
                    d = max(0.0, float(coal.distance(obj, obstacle, coal.DistanceRequest(), coal.DistanceResult())))
                    clearance[comp] = min(d, clearance.get(comp, np.inf))
        return touched, {comp: d for comp, d in clearance.items() if comp not in touched}

    def touching(self, q: np.ndarray) -> set:
        """Scene components the robot at ``q`` touches (no margin): RLBench ignores these when planning."""
        self._place_robot(q)
        request = coal.CollisionRequest()
        touched = set()
        for obstacle, comp in self.obstacles:
            for _, obj, _ in self._moving:
                if coal.collide(obj, obstacle, request, coal.CollisionResult()):
                    touched.add(comp)
                    break
        return touched

    def path_free(self, path: np.ndarray, resolution: float = 0.05) -> bool:
        """Check a joint-space polyline (N, 9), densified so joints move at most ``resolution`` rad."""
        for a, b in zip(path[:-1], path[1:]):
            n = max(1, int(np.ceil(np.max(np.abs(b[:7] - a[:7])) / resolution)))
            for t in np.linspace(0.0, 1.0, n + 1)[1:]:
                if self.in_collision(a + t * (b - a)):
                    return False
        return True
