"""Building blocks of the block-moving tasks: dynamic boxes (cubes, bars), flat coloured target
squares, RLBench's box proximity sensors as detection volumes, and poses in the task frame.

Everything is built at the origin and placed in ``init_episode`` relative to ``env.task_pose``
(the scene is rebuilt at every reset). Sizes are full edge lengths in metres unless a name says
``half``; colours RGB in [0, 1].
"""

from __future__ import annotations

import numpy as np
import sapien

from .builders import add_box
from .conditions import Volume

SQUARE_THICKNESS = 0.001  # visual-only target squares: 1 mm proud of the table top


def build_box_actor(scene, name: str, size, rgb, mass: float, friction: float | None = None):
    """A dynamic box of edge lengths ``size`` (3,) and ``mass`` kg (uniform density); ``friction``
    (static = dynamic) replaces the scene's default material (0.3)."""
    size = np.asarray(size, dtype=np.float64)
    builder = scene.create_actor_builder()
    density = mass / float(np.prod(size))
    if friction is None:
        add_box(builder, (0, 0, 0), size / 2, rgb, density=density)
    else:
        add_box(builder, (0, 0, 0), size / 2, rgb, collision=False)
        builder.add_box_collision(sapien.Pose(), size / 2, density=density,
                                  material=sapien.physx.PhysxMaterial(friction, friction, 0.0))
    builder.initial_pose = sapien.Pose()
    return builder.build(name=name)


def build_cube(scene, name: str, edge: float, rgb, mass: float):
    return build_box_actor(scene, name, (edge, edge, edge), rgb, mass)


def build_square(scene, name: str, edge_xy, rgb):
    """A flat coloured square with no collision (RLBench's non-respondable target shapes)."""
    builder = scene.create_actor_builder()
    add_box(builder, (0, 0, SQUARE_THICKNESS / 2), (edge_xy[0] / 2, edge_xy[1] / 2, SQUARE_THICKNESS / 2), rgb,
            collision=False)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def task_local(task_pose: sapien.Pose, xyz, yaw: float = 0.0) -> sapien.Pose:
    """World pose of a point ``xyz`` (task frame, z = 0 the table top) turned by ``yaw`` about the task's z."""
    return task_pose * sapien.Pose(p=np.asarray(xyz, dtype=np.float64), q=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def sensor_box(task_pose: sapien.Pose, xy, edge_xy, z0: float, height: float) -> Volume:
    """RLBench's box proximity sensor: footprint ``edge_xy`` centred at task (x, y), detecting from
    task height ``z0`` up ``height`` metres."""
    centre = task_local(task_pose, (xy[0], xy[1], z0 + height / 2))
    return Volume(centre, half_size=(edge_xy[0] / 2, edge_xy[1] / 2, height / 2))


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


def add_posed_box(builder, pose: sapien.Pose, size, rgb, collision: bool = True, density: float = 1000.0,
                  friction: float | None = None) -> None:
    """A box of edge lengths ``size`` (3,) at ``pose`` in an actor builder's frame (visual, and
    collision unless ``collision`` is False); ``friction`` (static = dynamic) replaces the scene's
    default material (0.3)."""
    half = [float(s) / 2 for s in size]
    builder.add_box_visual(pose, half, material=sapien.render.RenderMaterial(base_color=[*rgb, 1.0]))
    if collision:
        physical = None if friction is None else sapien.physx.PhysxMaterial(friction, friction, 0.0)
        builder.add_box_collision(pose, half, material=physical, density=density)


def build_gripped_bar(scene, name: str, size, rgb, mass: float, friction: float, solver_position_iterations: int):
    """:func:`build_box_actor` for a bar the gripper carries: PhysX solves the island it is in
    (the bar and the hand holding it) with at least ``solver_position_iterations`` position
    iterations. With the scene's 15, the pinch between the pads is under-converged and a long,
    light bar held near one end creeps round the pads' normal until its far end meets something."""
    actor = build_box_actor(scene, name, size, rgb, mass, friction=friction)
    for body in actor._bodies:
        body.set_solver_position_iterations(solver_position_iterations)
    return actor
