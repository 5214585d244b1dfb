"""In-memory form of one keystep demonstration: what the dataset reader returns.

Learning code sees only these types; it never imports the simulator.

Conventions (docs/DATASET.md):
- positions in metres, world frame; z up, table top at ``TABLE_TOP_Z``;
- quaternions are ``[qx, qy, qz, qw]`` (xyzw, as PolarNet and RLBench);
- a pose is ``[x, y, z, qx, qy, qz, qw]`` of the Panda TCP (between the fingertips).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CAMERAS = ("left_shoulder", "right_shoulder", "wrist", "front")
TABLE_TOP_Z = 0.752  # world z of the table surface, metres (RLBench's task-root height)


@dataclass
class CameraFrame:
    rgb: np.ndarray        # (H, W, 3) uint8
    depth: np.ndarray      # (H, W) float32, metres along the optical axis; 0 where nothing was hit
    intrinsic: np.ndarray  # (3, 3) float64, OpenCV convention (x right, y down, z forward)
    cam2world: np.ndarray  # (4, 4) float64, OpenCV camera frame -> world

    @property
    def xyz(self) -> np.ndarray:
        """(H, W, 3) float32 world-frame points back-projected from depth (zeros where depth == 0)."""
        h, w = self.depth.shape
        v, u = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
        z = self.depth.astype(np.float64)
        fx, fy = self.intrinsic[0, 0], self.intrinsic[1, 1]
        cx, cy = self.intrinsic[0, 2], self.intrinsic[1, 2]
        cam = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)  # (H, W, 3) camera frame
        world = cam @ self.cam2world[:3, :3].T + self.cam2world[:3, 3]
        world[z <= 0] = 0.0
        return world.astype(np.float32)


@dataclass
class Keystep:
    cameras: dict[str, CameraFrame]  # name -> frame, names from CAMERAS
    tcp_pose: np.ndarray             # (7,) float64 [x, y, z, qx, qy, qz, qw], world frame
    gripper_open: float              # 1.0 open, 0.0 closed
    qpos: np.ndarray                 # (9,) float64 Panda joints (7 arm + 2 fingers), radians / metres
    frame: int                       # index of this keystep in the episode's control steps
    # The motion that reached this keystep ignored collisions (RLBench's per-waypoint flag; 0.0 at
    # keystep 0 and wherever unknown). It belongs to the action that targets this keystep.
    ignore_collisions: float = 0.0

    def state(self) -> np.ndarray:
        """(9,) ``[x, y, z, qx, qy, qz, qw, open, ignore_collisions]``: this keystep as an action target."""
        return np.array([*self.tcp_pose, self.gripper_open, self.ignore_collisions], dtype=np.float64)


@dataclass
class Episode:
    task: str
    variation: int
    seed: int
    instructions: list[str]          # every template of the variation; [0] is PerAct's choice
    keysteps: list[Keystep] = field(default_factory=list)

    def actions(self) -> np.ndarray:
        """(K-1, 9) float64 keystep targets: for keystep k, the TCP pose, open state and collision flag
        of keystep k+1.

        Row layout ``[x, y, z, qx, qy, qz, qw, open, ignore_collisions]``: PerAct's action, what every
        agent hands the evaluator (docs/DATASET.md).
        """
        return np.array([k.state() for k in self.keysteps[1:]], dtype=np.float64)
