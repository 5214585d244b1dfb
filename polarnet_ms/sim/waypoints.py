"""What a task's expert declares: a sequence of TCP waypoints with RLBench's extension flags."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .poses import about_x

# TCP orientations (SAPIEN wxyz). The Panda TCP frame: +z is the approach axis, the fingers
# close along +-y.
TOP_DOWN = sapien.Pose(q=[0.0, 1.0, 0.0, 0.0])  # approach straight down (-z world), fingers along world y
# Horizontal grasp of a bar along x: approach along -y, fingers closing along z (+90 deg about x).
HORIZONTAL_GRASP = about_x(np.pi / 2)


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


# The Panda fingertips reach 9.5 mm beyond ManiSkill's TCP (panda_hand_tcp) along the approach axis.
FINGERTIP_BEYOND_TCP = 0.0095
