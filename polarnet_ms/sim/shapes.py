"""The objects the shape tasks move (place_shape_in_shape_sorter, insert_onto_square_peg): the five
sorter shapes and the square ring, and how a top-down hand carries a held object to a chosen place
(carry poses from the object's pose in the hand). Their outlines: :mod:`polarnet_ms.sim.polygons`; the
sorter box and the peg base they go into: :mod:`polarnet_ms.sim.furniture`.

As elsewhere in :mod:`polarnet_ms.sim`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, angles radians, colours RGB in [0, 1], poses SAPIEN (wxyz).
Footprints are (k, 2) counter-clockwise polygons in an object's own (x, y) plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import add_box, add_region, geometry_key, with_solver_iterations
from .polygons import clipped, crescent_polygon, regular_polygon, star_polygon

PAD_HALF_WIDTH = 0.008   # the Panda finger pads are 1.75 cm wide


# ----- the five sorter shapes -------------------------------------------------------------------
@dataclass(frozen=True)
class SorterShape:
    """A prism standing on its ``footprint``: ``period`` is its yaw symmetry; ``grip_axes`` the
    directions (shape frame) along which the fingers may close across it, the expert's first."""
    name: str
    footprint: np.ndarray
    height: float
    rgb: tuple
    period: float
    grip_axes: tuple

    def grip_centre(self, axis: float, pad_half_width: float = PAD_HALF_WIDTH) -> np.ndarray:
        """(x, y) in the shape frame for the TCP of fingers closing along ``axis``: on the line
        through the shape's extreme vertices that way (ties averaged), midway between where pads
        ``2 * pad_half_width`` wide centred on that line first touch the footprint."""
        u, v = np.array([np.cos(axis), np.sin(axis)]), np.array([-np.sin(axis), np.cos(axis)])
        along = self.footprint @ u
        ends = [self.footprint[np.abs(along - extreme) < 1e-6].mean(axis=0) for extreme in (along.max(), along.min())]
        lateral = float((ends[0] + ends[1]) @ v / 2)
        band = clipped(self.footprint, v, lateral - pad_half_width, lateral + pad_half_width) @ u
        return lateral * v + u * (band.max() + band.min()) / 2

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.footprint, axis=1).max())


def _triangle(side: float) -> np.ndarray:
    return regular_polygon(3, side / (2 * np.sqrt(3)), np.pi / 2)


SORTER_SHAPES = {s.name: s for s in (
    SorterShape("cube", regular_polygon(4, 0.0209, np.pi / 4), 0.0418, (0.0, 0.85, 1.0), np.pi / 2,
                (0.0, np.pi / 2)),                                          # across faces
    SorterShape("cylinder", regular_polygon(24, 0.02375), 0.0418, (1.0, 0.41, 1.0), 2 * np.pi / 24,
                tuple(np.pi * k / 6 for k in range(6))),
    SorterShape("triangular prism", _triangle(0.046), 0.039, (1.0, 0.7, 0.7), 2 * np.pi / 3,
                tuple(np.pi / 2 + 2 * np.pi * k / 3 for k in range(3))),
    SorterShape("star", star_polygon(0.0355, 0.0178, 0.0075), 0.035, (1.0, 0.99, 0.0), 2 * np.pi / 5,
                tuple(np.pi / 2 + 2 * np.pi * k / 5 for k in range(5))),     # tip against opposite tip
    SorterShape("moon", crescent_polygon(0.03, 0.02, 0.011), 0.035, (0.62, 0.99, 0.6), 2 * np.pi,
                (0.0,)),                 # from the back into the bite
)}


# PhysX position iterations for the island of a gripped object. With the scene's 15 the fingers
# sink 2-3 mm into what they squeeze (more at a corner), the object jitters between the pads, and
# it is flung when they let go; with these the pinch converges (~0.2 mm).
GRIPPED_SOLVER_ITERATIONS = 50


def build_sorter_shape(scene, shape: SorterShape, density: float = 500.0):
    """A dynamic prism, its frame at its centre (footprint origin, half its height)."""
    builder = scene.create_actor_builder()
    key = f"sorter_shape_{geometry_key(shape.footprint, [shape.height])}"
    add_region(builder, key, shape.footprint, (), -shape.height / 2, shape.height / 2, shape.rgb, density)
    builder.initial_pose = sapien.Pose(p=[0, 0, shape.height / 2])
    return with_solver_iterations(builder.build(name=shape.name.replace(" ", "_")), GRIPPED_SOLVER_ITERATIONS)


# ----- the square ring ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SquareRing:
    outer: float = 0.05
    inner: float = 0.033
    height: float = 0.01
    rgb: tuple = (0.23, 0.75, 1.0)


RING = SquareRing()


def build_square_ring(scene, name: str, ring: SquareRing = RING, mass: float = 0.02):
    """A dynamic square ring of four bars (convex parts), its frame at its centre."""
    builder = scene.create_actor_builder()
    half, wall = ring.outer / 2, (ring.outer - ring.inner) / 2
    density = mass / (ring.height * (ring.outer ** 2 - ring.inner ** 2))
    for sign in (-1, 1):
        add_box(builder, (sign * (half - wall / 2), 0, 0), (wall, ring.outer, ring.height), ring.rgb, density=density)
        add_box(builder, (0, sign * (half - wall / 2), 0), (ring.outer - 2 * wall, wall, ring.height), ring.rgb,
                density=density)
    builder.initial_pose = sapien.Pose(p=[0, 0, ring.height / 2])
    return with_solver_iterations(builder.build(name=name), GRIPPED_SOLVER_ITERATIONS)
