"""RLBench's ``SpawnBoundary`` for in-task randomisation (`rlbench/backend/spawn_boundary.py`).

Objects are sampled on a rectangular boundary in the task frame: yaw uniform in a range; x, y
uniform such that the object's rotated footprint lies inside; rejected if it overlaps an object
already placed or its centre is closer than ``min_distance`` to one. Up to 100 tries.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_TRIES = 100


class BoundaryError(RuntimeError):
    """No free spot on the boundary after MAX_TRIES samples."""


def _rotated_half_extents(half_xy, yaw: float) -> np.ndarray:
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    hx, hy = half_xy
    return np.array([c * hx + s * hy, s * hx + c * hy])


@dataclass
class SpawnBoundary:
    centre: tuple[float, float]        # boundary centre in the task frame (m)
    half_size: tuple[float, float]     # boundary half extents (m)
    placed: list = field(default_factory=list)  # (centre (2,), rotated half extents (2,))

    def sample(self, rng: np.random.Generator, half_xy, yaw_range=(-np.pi, np.pi),
               min_distance: float = 0.0) -> tuple[np.ndarray, float]:
        """Return ((x, y) in the task frame, yaw) for an object of footprint half extents ``half_xy``."""
        lo = np.asarray(self.centre) - np.asarray(self.half_size)
        hi = np.asarray(self.centre) + np.asarray(self.half_size)
        for _ in range(MAX_TRIES):
            yaw = float(rng.uniform(*yaw_range))
            ext = _rotated_half_extents(half_xy, yaw)
            if np.any(hi - lo < 2 * ext):
                raise BoundaryError("object larger than its spawn boundary")
            xy = rng.uniform(lo + ext, hi - ext)
            clash = any(np.all(np.abs(xy - c) < ext + e) or np.linalg.norm(xy - c) < min_distance
                        for c, e in self.placed)
            if not clash:
                self.placed.append((xy, ext))
                return xy, yaw
        raise BoundaryError(f"no free spot after {MAX_TRIES} tries")
