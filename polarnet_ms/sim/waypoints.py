"""What a task's expert declares: a sequence of TCP waypoints with RLBench's extension flags."""

from __future__ import annotations

from dataclasses import dataclass

import sapien


@dataclass(frozen=True)
class Waypoint:
    """Reach ``pose`` (world TCP pose), then set the gripper.

    gripper: None keeps it; otherwise the open amount in [0, 1] to actuate to after arriving
    (RLBench ``open_gripper()`` = 1.0, ``close_gripper()`` = 0.0, ``close_gripper(0.1)`` = 0.1).
    ignore_collisions / linear: RLBench's extension-string flags for the motion *to* this pose.
    anchor: name of the scene entity (actor or articulation, as in ``scene.actors`` /
    ``scene.articulations``) whose frame ``pose`` is rigid in, as RLBench's waypoint dummies are children
    of the object they act on. The dataset records that entity's pose beside each target, so the target
    can be checked for continuity in the object's frame (``scripts/target_continuity.py``).
    """
    pose: sapien.Pose
    gripper: float | None = None
    ignore_collisions: bool = False
    linear: bool = False
    name: str = ""
    anchor: str = ""
