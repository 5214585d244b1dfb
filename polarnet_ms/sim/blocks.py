"""Building blocks of the block-moving tasks: dynamic boxes (cubes, bars), flat coloured target
squares and RLBench's box proximity sensors as detection volumes (pose helpers: :mod:`polarnet_ms.sim.poses`).

Everything is built at the origin and placed in ``init_episode`` relative to ``env.task_pose``
(the scene is rebuilt at every reset). Sizes are full edge lengths in metres unless a name says
``half``; colours RGB in [0, 1].
"""

from __future__ import annotations

import numpy as np
import sapien

from .builders import build_box, with_solver_iterations
from .conditions import Volume
from .poses import task_local

SQUARE_THICKNESS = 0.001  # visual-only target squares: 1 mm proud of the table top


def build_box_actor(scene, name: str, size, rgb, mass: float, friction: float | None = None):
    """A dynamic box of edge lengths ``size`` (3,) and ``mass`` kg (uniform density); ``friction``
    (static = dynamic) replaces the scene's default material (0.3)."""
    return build_box(scene, name, np.asarray(size, dtype=np.float64) / 2, rgb, mass=mass, friction=friction)


def build_cube(scene, name: str, edge: float, rgb, mass: float):
    return build_box_actor(scene, name, (edge, edge, edge), rgb, mass)


def build_square(scene, name: str, edge_xy, rgb):
    """A flat coloured square with no collision (RLBench's non-respondable target shapes)."""
    return build_box(scene, name, (edge_xy[0] / 2, edge_xy[1] / 2, SQUARE_THICKNESS / 2), rgb, body="kinematic",
                     collision=False, at=(0, 0, SQUARE_THICKNESS / 2))


def sensor_box(task_pose: sapien.Pose, xy, edge_xy, z0: float, height: float) -> Volume:
    """RLBench's box proximity sensor: footprint ``edge_xy`` centred at task (x, y), detecting from
    task height ``z0`` up ``height`` metres."""
    centre = task_local(task_pose, (xy[0], xy[1], z0 + height / 2))
    return Volume(centre, half_size=(edge_xy[0] / 2, edge_xy[1] / 2, height / 2))


def build_gripped_bar(scene, name: str, size, rgb, mass: float, friction: float, solver_position_iterations: int):
    """:func:`build_box_actor` for a bar the gripper carries: PhysX solves the island it is in
    (the bar and the hand holding it) with at least ``solver_position_iterations`` position
    iterations. With the scene's 15, the pinch between the pads is under-converged and a long,
    light bar held near one end creeps round the pads' normal until its far end meets something."""
    return with_solver_iterations(build_box_actor(scene, name, size, rgb, mass, friction=friction),
                                  solver_position_iterations)
