"""Pose and yaw helpers shared by the scene builders and the tasks' experts.

Poses are ``sapien.Pose`` (quaternions SAPIEN's wxyz; :func:`wxyz` and :func:`xyzw` convert to and
from scipy's and the dataset's xyzw). Angles are radians; "yaw" is a rotation about world (or task) z.
"""

from __future__ import annotations

import numpy as np
import sapien


# ----- rotations about one axis -----------------------------------------------------------------
def about_x(angle: float, p=(0.0, 0.0, 0.0)) -> sapien.Pose:
    """A pose at ``p`` rotated by ``angle`` about its x axis."""
    return sapien.Pose(p=np.asarray(p, dtype=np.float64), q=[np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def about_y(angle: float, p=(0.0, 0.0, 0.0)) -> sapien.Pose:
    """A pose at ``p`` rotated by ``angle`` about its y axis."""
    return sapien.Pose(p=np.asarray(p, dtype=np.float64), q=[np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])


def about_z(angle: float, p=(0.0, 0.0, 0.0)) -> sapien.Pose:
    """A pose at ``p`` rotated by ``angle`` about its z axis."""
    return sapien.Pose(p=np.asarray(p, dtype=np.float64), q=[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def yaw_pose(p, yaw: float) -> sapien.Pose:
    """A pose at ``p`` rotated by ``yaw`` radians about world z."""
    return about_z(yaw, p)


# ----- quaternion order and rotation matrices ---------------------------------------------------
def wxyz(q_xyzw) -> np.ndarray:
    """A quaternion in SAPIEN's order from one in scipy's (xyzw)."""
    x, y, z, w = q_xyzw
    return np.array([w, x, y, z])


def xyzw(q_wxyz) -> np.ndarray:
    """A quaternion in scipy's and the dataset's order (xyzw) from one in SAPIEN's."""
    w, x, y, z = q_wxyz
    return np.array([x, y, z, w])


def pose_from_matrix(rotation: np.ndarray, p=(0.0, 0.0, 0.0)) -> sapien.Pose:
    """A pose at ``p`` with the (3, 3) ``rotation``."""
    from scipy.spatial.transform import Rotation

    return sapien.Pose(p=np.asarray(p, dtype=np.float64), q=wxyz(Rotation.from_matrix(rotation).as_quat()))


# ----- poses in the task frame ------------------------------------------------------------------
def task_local(task_pose: sapien.Pose, xyz, yaw: float = 0.0) -> sapien.Pose:
    """World pose of a point ``xyz`` (task frame, z = 0 the table top) turned by ``yaw`` about the task's z."""
    return task_pose * yaw_pose(xyz, yaw)


def raised(pose: sapien.Pose, dz: float) -> sapien.Pose:
    """``pose`` moved ``dz`` metres up world z."""
    return sapien.Pose(p=pose.p + np.array([0.0, 0.0, dz]), q=pose.q)


def yaw_of(pose: sapien.Pose) -> float:
    """Rotation of ``pose``'s x axis about world z (rad)."""
    x_axis = pose.to_transformation_matrix()[:3, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def nearest_equivalent(yaw: float, reference: float, period: float = np.pi / 2) -> float:
    """The yaw equal to ``yaw`` modulo ``period`` closest to ``reference``."""
    return reference + (yaw - reference + period / 2) % period - period / 2
