"""Rotation conventions shared by the model's input embedding and its rotation head.

Quaternions are xyzw (the dataset's order). Euler angles are scipy's ``as_euler("xyz")``: extrinsic
x, y, z, so ``R = Rz(c) Ry(b) Rx(a)``, with a, c in [-pi, pi] and b in [-pi/2, pi/2].

Discrete rotation (an option of the head, as PerAct and the reference code's ``use_discrete_rot``):
each Euler angle in ``bins`` classes of ``2 pi / bins`` over [-pi, pi) (72 bins = 5 degrees).
"""

from __future__ import annotations

import math

import torch


def quat_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """q (B, 4) xyzw (any norm) -> (B, 3) radians, scipy's ``R.from_quat(q).as_euler('xyz')``;
    away from gimbal lock the two agree exactly."""
    x, y, z, w = (q / q.norm(dim=-1, keepdim=True)).unbind(-1)
    r00 = 1 - 2 * (y * y + z * z)
    r10 = 2 * (x * y + z * w)
    r20 = 2 * (x * z - y * w)
    r21 = 2 * (y * z + x * w)
    r22 = 1 - 2 * (x * x + y * y)
    a = torch.atan2(r21, r22)
    b = torch.asin((-r20).clamp(-1.0, 1.0))
    c = torch.atan2(r10, r00)
    return torch.stack([a, b, c], dim=-1)


def euler_xyz_to_quat(e: torch.Tensor) -> torch.Tensor:
    """e (B, 3) radians, extrinsic xyz -> (B, 4) unit quaternion xyzw (scipy's ``from_euler('xyz')``)."""
    ca, cb, cc = (e / 2).cos().unbind(-1)
    sa, sb, sc = (e / 2).sin().unbind(-1)
    # q = qz(c) * qy(b) * qx(a)
    return torch.stack([sa * cb * cc - ca * sb * sc,
                        ca * sb * cc + sa * cb * sc,
                        ca * cb * sc - sa * sb * cc,
                        ca * cb * cc + sa * sb * sc], dim=-1)


def euler_bins(q: torch.Tensor, bins: int) -> torch.Tensor:
    """q (B, 4) xyzw -> (B, 3) long: the bin of each Euler angle."""
    width = 2 * math.pi / bins
    return ((quat_to_euler_xyz(q) + math.pi) / width).floor().long().clamp(0, bins - 1)


def bin_centres_to_quat(index: torch.Tensor, bins: int) -> torch.Tensor:
    """index (B, 3) long bins -> (B, 4) xyzw quaternion of the bins' centres."""
    width = 2 * math.pi / bins
    return euler_xyz_to_quat(-math.pi + (index.to(torch.float32) + 0.5) * width)
