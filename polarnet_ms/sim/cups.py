"""Builders of the cup tasks (stack_cups, place_cups): tapered cups that nest, mugs with a handle,
and a mug tree with slanted spokes.

As in :mod:`polarnet_ms.sim.builders`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, colours RGB in [0, 1], poses SAPIEN (wxyz). Hollow shapes
collide through boxes: rings of sector boxes for the cup's and the mug's walls, three bars for
the mug's handle; visuals are revolved or primitive meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import add_box, add_cylinder_z, friction_material, material, with_solver_iterations
from .meshes import cached_mesh_file
from .poses import about_y, about_z


# ----- stack_cups -----------------------------------------------------------------------------
@dataclass(frozen=True)
class CupShape:
    """A plastic cup, its frame at the centre of its bottom: a conical body (outer radius
    ``bottom_radius`` at z = 0 growing ``slope`` per metre of height up to ``body_top``), a flat
    ledge at ``body_top`` out to a vertical rim band (``band_thickness``) up to ``height``.

    A cup dropped into another rests with its ledge on the lower cup's band top, ``nest_step``
    higher; its cone then stays ``nest_clearance`` inside the lower cup's cone, the corners of
    its ``sectors`` wall boxes included. The band is what the gripper pinches (one finger inside).
    """
    bottom_radius: float = 0.028
    slope: float = 0.13
    body_top: float = 0.11
    height: float = 0.14             # 14 cm tall, 9.4 cm across the rim (RLBench's cup)
    rim_radius: float = 0.047
    wall: float = 0.0015             # the cone's horizontal thickness
    band_thickness: float = 0.0025
    ledge: float = 0.003
    floor: float = 0.003
    sectors: int = 16

    def outer_radius(self, z: float) -> float:
        return self.bottom_radius + self.slope * z

    @property
    def nest_step(self) -> float:
        return self.height - (self.body_top - self.ledge)

    @property
    def chord(self) -> float:
        """A sector box's corners stand this fraction of a radius outside its flat face."""
        return 1.0 / np.cos(np.pi / self.sectors) - 1.0

    @property
    def nest_clearance(self) -> float:
        """Radial gap between a nested cup's cone and the cone it sits in (m)."""
        return self.slope * self.nest_step - self.wall - self.outer_radius(self.body_top) * self.chord

    @property
    def band_mid_radius(self) -> float:
        """Radius half-way through the band's boxes at their middles, where the finger pads pinch it."""
        return self.rim_radius - self.band_thickness / 2

    def sector_angle(self, k: int) -> float:
        """Cup-frame azimuth of the middle of sector ``k``'s flat faces (the pads lie flat there)."""
        return 2 * np.pi * (k + 0.5) / self.sectors


CUP = CupShape()


def add_cup_collision(builder, shape: CupShape, density: float, physical_material) -> None:
    """The cup's walls as ``shape.sectors`` boxes per ring (cone, ledge, band) and a square floor.

    Boxes, not convex hulls: PhysX's contact generation reported false, deep penetrations between
    the finger boxes and thin (1.5-3 mm) convex-hull sectors, flinging the cup.
    """
    s = shape
    half_angle = np.pi / s.sectors
    top_outer = s.outer_radius(s.body_top)
    tilt = np.arctan(s.slope)
    cone_mid = (s.outer_radius(0.0) + top_outer) / 2 - s.wall / 2
    rings = [  # (radial centre, z centre, radial half thickness, half height, tilt about the tangent)
        (cone_mid, s.body_top / 2, s.wall / 2, np.hypot(s.body_top, s.slope * s.body_top) / 2, tilt),
        ((top_outer - s.wall + s.rim_radius) / 2, s.body_top - s.ledge / 2,
         (s.rim_radius - top_outer + s.wall) / 2, s.ledge / 2, 0.0),
        (s.rim_radius - s.band_thickness / 2, (s.body_top + s.height) / 2, s.band_thickness / 2,
         (s.height - s.body_top) / 2, 0.0),
    ]
    for k in range(s.sectors):
        azimuth = s.sector_angle(k)
        turn = about_z(azimuth)
        for radius, z, half_t, half_h, lean in rings:
            # Outward along the box's x, tangent along its y; lean tips its top outward.
            half_w = (radius + half_t) * np.tan(half_angle) + half_t
            pose = turn * about_y(lean, [radius, 0.0, z])
            add_box(builder, pose, [2 * half_t, 2 * half_w, 2 * half_h], density=density, friction=physical_material)
    floor_half = s.bottom_radius * np.cos(np.pi / 4) - s.wall
    add_box(builder, (0, 0, s.floor / 2), [2 * floor_half, 2 * floor_half, s.floor], density=density,
            friction=physical_material)


def cup_visual_file(shape: CupShape = CUP, sections: int = 24) -> str:
    """The cup's surface (outside, rim, inside, floor) revolved from its profile: 24 x 14 quads."""
    import trimesh

    def make():
        s = shape
        top_outer, band_inner = s.outer_radius(s.body_top), s.rim_radius - s.band_thickness
        # (radius, z), counter-clockwise seen with the axis on the left: up the outside, down the inside.
        profile = [(0.0, 0.0), (s.bottom_radius, 0.0), (top_outer, s.body_top - s.ledge),
                   (s.rim_radius, s.body_top - s.ledge), (s.rim_radius, s.height), (band_inner, s.height),
                   (band_inner, s.body_top), (top_outer - s.wall, s.body_top),
                   (s.bottom_radius - s.wall, s.floor), (0.0, s.floor)]
        return trimesh.creation.revolve(np.array(profile), sections=sections)

    return cached_mesh_file(f"cup_visual_v1_{_key(shape)}_{sections}.obj", make)


def _key(shape) -> str:
    """A short content key of a frozen shape dataclass (cache file names change with the geometry)."""
    import hashlib

    return hashlib.sha1(repr(shape).encode()).hexdigest()[:10]


def build_cup(scene, name: str, rgb, density: float = 1000.0, friction: float = 0.6, shape: CupShape = CUP):
    """A dynamic cup (~60 g), its frame at the centre of its bottom."""
    builder = scene.create_actor_builder()
    add_cup_collision(builder, shape, density, friction_material(friction))
    builder.add_visual_from_file(cup_visual_file(shape), material=material(rgb))
    builder.initial_pose = sapien.Pose()
    return builder.build(name=name)


# ----- place_cups -----------------------------------------------------------------------------
MUG_WHITE = (0.95, 0.95, 0.95)
TREE_WOOD = (0.62, 0.45, 0.30)


@dataclass(frozen=True)
class MugShape:
    """A mug, its frame at the centre of its bottom, the handle along +x: a loop of three bars
    (top, outer, bottom) whose hole spans ``hole_radial`` from the axis and ``hole_z`` in height.
    9.5 x 6.6 x 8.3 cm overall (RLBench's mug: ~9.7 x 6.6 x 8.3 cm)."""
    radius: float = 0.033
    height: float = 0.083
    wall: float = 0.004
    floor: float = 0.005
    sectors: int = 16
    bar: float = 0.008               # the handle bars' thickness
    bar_half_width: float = 0.005    # ... and half width (along the mug's y)
    hole_radial: tuple[float, float] = (0.033, 0.054)
    hole_z: tuple[float, float] = (0.023, 0.062)

    @property
    def hole_centre(self) -> np.ndarray:
        return np.array([sum(self.hole_radial) / 2, 0.0, sum(self.hole_z) / 2])


MUG = MugShape()


def build_mug(scene, name: str, rgb=MUG_WHITE, density: float = 800.0, friction: float = 0.8,
              shape: MugShape = MUG, solver_position_iterations: int = 40, angular_damping: float = 3.0):
    """A dynamic mug (~75 g): a ring of wall boxes, a square floor box and the handle's bars.
    PhysX solves the island it is in (e.g. the hand carrying it) with at least
    ``solver_position_iterations`` position iterations: the scene's 15 let a mug swung round by
    the arm creep out of the pads. ``angular_damping`` (1/s) stands for the friction of a handle
    turning on its spoke: undamped, a hung mug swings for many seconds, into the arm's next path."""
    s = shape
    physical = friction_material(friction)
    builder = scene.create_actor_builder()
    radius = s.radius - s.wall / 2
    half_w = s.radius * np.tan(np.pi / s.sectors) + s.wall / 2
    for k in range(s.sectors):
        azimuth = 2 * np.pi * k / s.sectors          # flat faces at +-y, where the pads close
        pose = about_z(azimuth, [radius * np.cos(azimuth), radius * np.sin(azimuth), s.height / 2])
        add_box(builder, pose, [s.wall, 2 * half_w, s.height], density=density, friction=physical)
    floor_half = (s.radius - s.wall) * np.cos(np.pi / 4)
    add_box(builder, (0, 0, s.floor / 2), [2 * floor_half, 2 * floor_half, s.floor], density=density,
            friction=physical)
    (r0, r1), (z0, z1) = s.hole_radial, s.hole_z
    bars = [((r0 + r1 + s.bar) / 2 - s.wall / 2, z1 + s.bar / 2, (r1 + s.bar - r0 + s.wall) / 2, s.bar / 2),  # top
            (r1 + s.bar / 2, (z0 + z1) / 2, s.bar / 2, (z1 - z0) / 2),                                       # outer
            ((r0 + r1 + s.bar) / 2 - s.wall / 2, z0 - s.bar / 2, (r1 + s.bar - r0 + s.wall) / 2, s.bar / 2)]  # bottom
    for x, z, half_x, half_z in bars:
        add_box(builder, (x, 0.0, z), [2 * half_x, 2 * s.bar_half_width, 2 * half_z], rgb, density=density,
                friction=physical)
    builder.add_visual_from_file(mug_visual_file(shape), material=material(rgb))
    builder.initial_pose = sapien.Pose()
    mug = with_solver_iterations(builder.build(name=name), solver_position_iterations)
    mug.angular_damping = angular_damping
    return mug


def mug_visual_file(shape: MugShape = MUG, sections: int = 20) -> str:
    """The mug's body (outside, rim, inside, floor) revolved from its profile."""
    import trimesh

    def make():
        s = shape
        profile = [(0.0, 0.0), (s.radius, 0.0), (s.radius, s.height), (s.radius - s.wall, s.height),
                   (s.radius - s.wall, s.floor), (0.0, s.floor)]
        return trimesh.creation.revolve(np.array(profile), sections=sections)

    return cached_mesh_file(f"mug_visual_v1_{_key(shape)}_{sections}.obj", make)


@dataclass(frozen=True)
class MugTreeShape:
    """A static mug tree, its frame at the centre of its base on the table: a square base, a
    pole and four spokes (capsules) leaving the pole at ``spoke_yaws`` (tree frame) and
    ``spoke_heights``, slanted ``spoke_slant`` up from horizontal."""
    base_half: float = 0.075         # 0.15 m footprint
    base_height: float = 0.02
    pole_radius: float = 0.015
    pole_height: float = 0.32
    spoke_radius: float = 0.0065     # 1.3 cm across
    spoke_length: float = 0.095
    spoke_slant: float = np.deg2rad(20.0)
    spoke_yaws: tuple = (0.0, np.pi / 2, np.pi, 3 * np.pi / 2)
    spoke_heights: tuple = (0.149, 0.210, 0.149, 0.210)

    def spoke_direction(self, k: int) -> np.ndarray:
        """Unit vector along spoke ``k``, root to tip (tree frame)."""
        yaw, c = self.spoke_yaws[k], np.cos(self.spoke_slant)
        return np.array([c * np.cos(yaw), c * np.sin(yaw), np.sin(self.spoke_slant)])

    def spoke_root(self, k: int) -> np.ndarray:
        """Where spoke ``k``'s axis leaves the pole's surface (tree frame)."""
        yaw = self.spoke_yaws[k]
        return np.array([self.pole_radius * np.cos(yaw), self.pole_radius * np.sin(yaw), self.spoke_heights[k]])

    def spoke_pose(self, k: int) -> sapien.Pose:
        """Tree-frame pose of spoke ``k``'s middle, its x along the spoke, its y horizontal."""
        yaw, pitch = self.spoke_yaws[k], -self.spoke_slant    # about +y: -pitch lifts +x
        middle = self.spoke_root(k) + self.spoke_direction(k) * self.spoke_length / 2
        return sapien.Pose(p=middle) * about_z(yaw) * about_y(pitch)


MUG_TREE = MugTreeShape()


def build_mug_tree(scene, name: str = "mug_tree", shape: MugTreeShape = MUG_TREE, spoke_friction: float = 1.0):
    """A kinematic mug tree; its spokes are high-friction capsules so a hung mug stays put."""
    s = shape
    builder = scene.create_actor_builder()
    add_box(builder, (0, 0, s.base_height / 2), [2 * s.base_half, 2 * s.base_half, s.base_height], TREE_WOOD,
            density=1000.0)
    add_cylinder_z(builder, (0, 0, s.pole_height / 2), s.pole_radius, s.pole_height / 2, TREE_WOOD)
    grip = friction_material(spoke_friction)
    for k in range(len(s.spoke_yaws)):
        pose, half_length = s.spoke_pose(k), s.spoke_length / 2 - s.spoke_radius
        builder.add_capsule_collision(pose, s.spoke_radius, half_length, material=grip)
        builder.add_capsule_visual(pose, s.spoke_radius, half_length, material=material(TREE_WOOD))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)
