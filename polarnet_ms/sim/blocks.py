"""Building blocks of the block-moving tasks: dynamic boxes (cubes, bars) and flat coloured target squares
(RLBench's box proximity sensors: :func:`polarnet_ms.sim.conditions.sensor_box`).

Everything is built at the origin and placed in ``init_episode`` relative to ``env.task_pose``
(the scene is rebuilt at every reset). Sizes are full edge lengths in metres unless a name says
``half``; colours RGB in [0, 1].
"""

from __future__ import annotations

from .builders import build_box, with_solver_iterations

SQUARE_THICKNESS = 0.001  # visual-only target squares: 1 mm proud of the table top


def build_cube(scene, name: str, edge: float, rgb, mass: float):
    return build_box(scene, name, (edge, edge, edge), rgb, mass=mass)


def build_square(scene, name: str, edge_xy, rgb):
    """A flat coloured square with no collision (RLBench's non-respondable target shapes)."""
    return build_box(scene, name, (edge_xy[0], edge_xy[1], SQUARE_THICKNESS), rgb, body="kinematic",
                     collision=False, at=(0, 0, SQUARE_THICKNESS / 2))


def build_gripped_bar(scene, name: str, size, rgb, mass: float, friction: float, solver_position_iterations: int):
    """A dynamic box (:func:`build_box`) for a bar the gripper carries: PhysX solves the island it is in
    (the bar and the hand holding it) with at least ``solver_position_iterations`` position
    iterations. With the scene's 15, the pinch between the pads is under-converged and a long,
    light bar held near one end creeps round the pads' normal until its far end meets something."""
    return with_solver_iterations(build_box(scene, name, size, rgb, mass=mass, friction=friction),
                                  solver_position_iterations)
