"""The hand: the TCP orientations the experts grasp with, whether and how an object is held, and where
the hand goes to carry a held object somewhere.

Poses are ``sapien.Pose`` (SAPIEN's wxyz). The Panda TCP frame (ManiSkill's ``panda_hand_tcp``): +z is the
approach axis, the fingers close along +-y.
"""

from __future__ import annotations

import numpy as np
import sapien

from .poses import about_x, yaw_of, yaw_pose

# ----- TCP orientations -------------------------------------------------------------------------
TOP_DOWN = sapien.Pose(q=[0.0, 1.0, 0.0, 0.0])  # approach straight down (-z world), fingers along world y
# Horizontal grasp of a bar along x: approach along -y, fingers closing along z (+90 deg about x).
HORIZONTAL_GRASP = about_x(np.pi / 2)

# The Panda fingertips reach 9.5 mm beyond ManiSkill's TCP (panda_hand_tcp) along the approach axis.
FINGERTIP_BEYOND_TCP = 0.0095


def pitched_grasp(tcp, along, pitch: float, tool_x_up: bool = True) -> sapien.Pose:
    """A TCP pose at ``tcp`` approaching along the horizontal direction of ``along`` (3,), tilted
    ``pitch`` rad below horizontal, the fingers closing horizontally across it; of the two rolls by
    pi about the approach, the one with the tool x axis upward (``tool_x_up``) or downward. The same
    roll keeps a flat object held this way flat wherever it is carried."""
    heading = np.array([along[0], along[1], 0.0]) / np.linalg.norm(along[:2])
    approach = np.cos(pitch) * heading - np.array([0.0, 0.0, np.sin(pitch)])
    closing = np.array([-heading[1], heading[0], 0.0])
    tool_x = np.cross(closing, approach)
    if (tool_x[2] > 0) != tool_x_up:
        closing, tool_x = -closing, -tool_x
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([tool_x, closing, approach])
    frame[:3, 3] = tcp
    return sapien.Pose(frame)


# ----- an object in the hand --------------------------------------------------------------------
def grasping(agent, actor) -> bool:
    """Whether ``agent``'s gripper holds ``actor`` now."""
    return bool(agent.is_grasping(actor)[0])


def hand_and_object(agent, actor, grasp: sapien.Pose, grasped_at: sapien.Pose | None = None):
    """(TCP pose, ``actor``'s pose), both world: measured while ``actor`` is held; otherwise (the
    reset's reachability check, before the grasp) the planned ``grasp`` and the actor at
    ``grasped_at`` (default: where it is now)."""
    if grasping(agent, actor):
        return agent.tcp.pose.sp, actor.pose.sp
    return grasp, actor.pose.sp if grasped_at is None else grasped_at


def pose_in_hand(agent, actor, grasp: sapien.Pose) -> sapien.Pose:
    """``actor``'s pose in the TCP frame: measured while held, else as ``grasp`` would hold it."""
    tcp, pose = hand_and_object(agent, actor, grasp)
    return tcp.inv() * pose


# ----- carrying ---------------------------------------------------------------------------------
def carry_pose(hand: sapien.Pose, held: sapien.Pose, xyz, yaw: float) -> sapien.Pose:
    """The top-down TCP pose that puts an object held with the hand at ``hand`` and the object
    at ``held`` (both world) at world ``xyz`` (its frame) and yaw ``yaw``: the object's offset,
    height and turn in the hand are kept."""
    turn = yaw - yaw_of(held)
    c, s = np.cos(turn), np.sin(turn)
    offset = np.array([[c, -s], [s, c]]) @ (np.asarray(hand.p[:2]) - np.asarray(held.p[:2]))
    tcp = np.asarray(xyz, dtype=np.float64) + [*offset, hand.p[2] - held.p[2]]
    return yaw_pose(tcp, yaw_of(hand) + turn) * TOP_DOWN


def carry_held(agent, actor, grasp: sapien.Pose, grasped_at: sapien.Pose, xyz, yaw: float) -> sapien.Pose:
    """:func:`carry_pose` for ``actor`` in ``agent``'s hand: from their poses now while it is held,
    else (the reset's reachability check, before the grasp) from the planned ``grasp`` of the
    actor at ``grasped_at``."""
    return carry_pose(*hand_and_object(agent, actor, grasp, grasped_at), xyz, yaw)
