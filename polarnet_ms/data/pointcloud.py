"""Keystep observation -> PolarNet point cloud (PolarNet's
`polarnet/preprocess/generate_pcd_dataset_keysteps.py`), the same code in training and evaluation.

Pipeline per keystep:
  1. merge the chosen cameras' world-frame points (+ rgb), dropping pixels with no depth;
  2. crop to the workspace box (background removal) and, unless the task keeps its table points (its
     ``keeps_table_points``, recorded in its dataset), remove the table:
     keep z > TABLE_REMOVAL_Z. One rule for every task in training and evaluation (the official
     offline script crops only inside its table-removal branch, so its train and test clouds differ).
     If nothing survives, the uncropped cloud is used (as the official evaluation does);
  3. centre = gripper xyz (or the cropped cloud's mean); radius = farthest cropped, pre-voxel point;
  4. 1 cm voxel grid (open3d), averaged position and colour;
  5. features [xyz_n(3) | rgb in [-1,1] (3) | normal (3) | height above table, m (1)], optional parts
     switched off by the config; normals from open3d (radius 2 cm, 30 nn, unoriented) in world metres.
Sampling 2048 points (random permutation, tiled when short) happens per training step / per act.

Workspace constants are in OUR scene's world frame, which is RLBench's (metres; the robot base at
x = -0.268, the table top at TABLE_TOP_Z = 0.752, z up). The boxes are RLBench's, which cover our table and
robot just as well; TABLE_REMOVAL_Z sits 8 mm above the top so that depth noise and the 1 cm voxel
averaging cannot leave table points behind (RLBench's 0.76 is 8 mm above its own 0.752 table top).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np

from .episode import CAMERAS, TABLE_TOP_Z, Keystep

X_BBOX = (-0.5, 1.5)   # world metres, strict inequalities
Y_BBOX = (-1.0, 1.0)
Z_BBOX = (0.2, 2.0)
TABLE_MARGIN = 0.008
TABLE_REMOVAL_Z = TABLE_TOP_Z + TABLE_MARGIN


@dataclass(frozen=True)
class PointCloudConfig:
    cameras: tuple[str, ...] = CAMERAS
    use_rgb: bool = True
    use_normal: bool = True
    use_height: bool = True
    origin: str = "gripper"          # "gripper" | "center"
    remove_table: bool = True        # except for a task that keeps its table points
    remove_background: bool = True  # crop to X/Y/Z_BBOX
    voxel_size: float = 0.01         # metres
    npoints: int = 2048

    @property
    def in_channels(self) -> int:
        return 3 + 3 * self.use_rgb + 3 * self.use_normal + self.use_height

    def key(self) -> str:
        """Short hash of every field that changes the cached (pre-sampling) features."""
        fields = {k: v for k, v in asdict(self).items() if k != "npoints"}
        return hashlib.sha1(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:10]


@dataclass
class VoxelCloud:
    fts: np.ndarray      # (N, C) float32, channels as in the module docstring
    center: np.ndarray   # (3,) float32 world metres
    radius: float        # metres


def merge_cameras(keystep: Keystep, cameras: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """-> xyz (P, 3) float64 world metres, rgb (P, 3) uint8 of every pixel with depth."""
    xyz, rgb = [], []
    for name in cameras:
        cam = keystep.cameras[name]
        valid = cam.depth.reshape(-1) > 0
        xyz.append(cam.xyz.reshape(-1, 3)[valid])
        rgb.append(cam.rgb.reshape(-1, 3)[valid])
    return np.concatenate(xyz).astype(np.float64), np.concatenate(rgb)


def crop_mask(xyz: np.ndarray, keep_table: bool, cfg: PointCloudConfig) -> np.ndarray:
    """(P, 3) -> (P,) bool: inside the workspace box and (unless ``keep_table``, the task's
    ``keeps_table_points``) above the table."""
    keep = np.ones(len(xyz), dtype=bool)
    if cfg.remove_background:
        for axis, (lo, hi) in enumerate((X_BBOX, Y_BBOX, Z_BBOX)):
            keep &= (xyz[:, axis] > lo) & (xyz[:, axis] < hi)
    if cfg.remove_table and not keep_table:
        keep &= xyz[:, 2] > TABLE_REMOVAL_Z
    return keep


def process_keystep(keystep: Keystep, keep_table: bool, cfg: PointCloudConfig) -> VoxelCloud:
    """Steps 1-5 of the module docstring for one keystep."""
    import open3d as o3d

    xyz, rgb = merge_cameras(keystep, cfg.cameras)
    keep = crop_mask(xyz, keep_table, cfg)
    if keep.any():
        xyz, rgb = xyz[keep], rgb[keep]
    center = keystep.tcp_pose[:3] if cfg.origin == "gripper" else xyz.mean(0)
    radius = float(np.linalg.norm(xyz - center, axis=1).max())

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pcd.colors = o3d.utility.Vector3dVector(rgb / 255.0)
    pcd = pcd.voxel_down_sample(cfg.voxel_size)  # averages points and colours per voxel
    parts = [(np.asarray(pcd.points) - center) / radius]
    if cfg.use_rgb:
        parts.append(np.asarray(pcd.colors) * 2.0 - 1.0)
    if cfg.use_normal:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * cfg.voxel_size, max_nn=30))
        parts.append(np.asarray(pcd.normals))
    if cfg.use_height:
        parts.append(np.asarray(pcd.points)[:, 2:3] - TABLE_TOP_Z)
    fts = np.concatenate(parts, axis=1).astype(np.float32)
    return VoxelCloud(fts, np.asarray(center, dtype=np.float32), radius)


def sample_points(fts: np.ndarray, npoints: int, rng: np.random.Generator) -> np.ndarray:
    """(N, C) -> (npoints, C): a random permutation, tiled when N < npoints."""
    perm = rng.permutation(len(fts))
    reps = -(-npoints // len(fts))
    return fts[np.tile(perm, reps)[:npoints]]
