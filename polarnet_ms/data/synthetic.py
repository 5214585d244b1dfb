"""Synthetic keystep episodes for tests and benchmarks of the learning side: no simulator.

A toy scene in our world frame: floor (z = 0), a back wall (x = 1.8, outside the workspace box),
a table top at TABLE_TOP_Z (x in [-0.4, 0.8], y in [-0.7, 0.7]) and a few coloured boxes on it,
ray-cast into the four pinhole cameras as depth (metres along the optical axis) + rgb. The TCP moves
to a randomly placed red box: start -> above -> at box -> close -> lift (5 keysteps).
"""

from __future__ import annotations

import numpy as np

from polarnet_ms.data.episode import CAMERAS, TABLE_TOP_Z, CameraFrame, Episode, Keystep

TABLE_RECT = ((-0.4, 0.8), (-0.7, 0.7))
DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # xyzw: 180 deg about x, gripper pointing down
INSTRUCTIONS = ["pick up the red block", "grasp the red cube and lift it"]


def look_at(eye, target) -> np.ndarray:
    """(4, 4) OpenCV camera-to-world: z forward to target, x right, y down."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z], axis=1)
    m[:3, 3] = eye
    return m


def render(cam2world: np.ndarray, res: int, boxes: list[tuple]) -> CameraFrame:
    """Ray-cast the scene; boxes are (center (3,), half extents (3,), rgb (3,) uint8)."""
    f = res * 0.9
    k = np.array([[f, 0, res / 2], [0, f, res / 2], [0, 0, 1.0]])
    v, u = np.mgrid[0:res, 0:res].astype(float) + 0.5
    rays_c = np.stack([(u - k[0, 2]) / f, (v - k[1, 2]) / f, np.ones_like(u)], -1).reshape(-1, 3)
    d = rays_c @ cam2world[:3, :3].T        # (P, 3) world directions, camera z component = 1
    o = cam2world[:3, 3]
    depth = np.full(len(d), np.inf)
    rgb = np.zeros((len(d), 3), np.uint8)

    def hit(t, colour):
        closer = (t > 1e-6) & (t < depth)
        depth[closer] = t[closer]
        rgb[closer] = colour

    with np.errstate(divide="ignore", invalid="ignore"):
        t = (0.0 - o[2]) / d[:, 2]                                      # floor
        hit(np.where(np.isfinite(t), t, np.inf), (90, 90, 90))
        t = (1.8 - o[0]) / d[:, 0]                                      # back wall
        hit(np.where(np.isfinite(t), t, np.inf), (200, 200, 180))
        t = (TABLE_TOP_Z - o[2]) / d[:, 2]                              # table top
        p = o + t[:, None] * d
        on = (p[:, 0] > TABLE_RECT[0][0]) & (p[:, 0] < TABLE_RECT[0][1]) \
            & (p[:, 1] > TABLE_RECT[1][0]) & (p[:, 1] < TABLE_RECT[1][1])
        hit(np.where(on, t, np.inf), (150, 110, 70))
        for center, half, colour in boxes:
            t1 = (center - half - o) / d
            t2 = (center + half - o) / d
            tmin = np.minimum(t1, t2).max(1)
            tmax = np.maximum(t1, t2).min(1)
            hit(np.where((tmax >= np.maximum(tmin, 0)) & (tmin > 0), tmin, np.inf), colour)
    depth[~np.isfinite(depth)] = 0.0
    return CameraFrame(rgb.reshape(res, res, 3), depth.reshape(res, res).astype(np.float32), k, cam2world)


def make_episode(seed: int, res: int = 64, task: str = "pick_red_block") -> Episode:
    rng = np.random.default_rng(seed)
    red = np.array([rng.uniform(0.0, 0.35), rng.uniform(-0.3, 0.3), TABLE_TOP_Z + 0.03])
    boxes = [(red, np.array([0.03, 0.03, 0.03]), (220, 30, 30)),
             (np.array([0.45, -0.35, TABLE_TOP_Z + 0.05]), np.array([0.04, 0.04, 0.05]), (30, 30, 220)),
             (np.array([0.5, 0.4, TABLE_TOP_Z + 0.02]), np.array([0.05, 0.03, 0.02]), (30, 200, 30))]
    fixed = {"left_shoulder": look_at([-0.35, 0.55, 1.6], [0.2, 0.0, 0.75]),
             "right_shoulder": look_at([-0.35, -0.55, 1.6], [0.2, 0.0, 0.75]),
             "front": look_at([1.3, 0.0, 1.5], [0.1, 0.0, 0.75])}
    waypoints = [(np.array([-0.1, 0.0, 1.25]), 1.0), (red + [0, 0, 0.15], 1.0), (red.copy(), 1.0),
                 (red.copy(), 0.0), (red + [0, 0, 0.25], 0.0)]
    keysteps = []
    for i, (tcp, open_) in enumerate(waypoints):
        held = [(tcp.copy(), b[1], b[2]) if (open_ == 0.0 and j == 0) else b for j, b in enumerate(boxes)]
        cams = {name: render(fixed[name], res, held) for name in fixed}
        cams["wrist"] = render(look_at(tcp + [0.0, 0.0, 0.08], tcp - [0.05, 0.0, 1.0]), res, held)
        keysteps.append(Keystep({n: cams[n] for n in CAMERAS}, np.concatenate([tcp, DOWN]), open_,
                                np.zeros(9), frame=10 * i, ignore_collisions=float(i == 2)))  # descent onto the block
    return Episode(task, 0, seed, list(INSTRUCTIONS), keysteps)
