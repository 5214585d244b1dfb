"""Builders of light_bulb_in and put_money_in_safe: light bulbs in round holders, a desk lamp with
a socket, and a safe with three shelves whose door stands open.

As elsewhere in :mod:`polarnet_ms.sim`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, colours RGB in [0, 1], poses SAPIEN (wxyz). The money stack is
:func:`polarnet_ms.sim.blocks.build_gripped_bar` (a dynamic box solved with extra iterations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import ALONG_Z, add_box, add_cylinder_z, friction_material, material, with_solver_iterations
from .meshes import cached_mesh_file
from .poses import about_z


def add_ring(builder, z0: float, z1: float, inner_radius: float, wall: float, rgb, segments: int = 16) -> None:
    """A z-axis tube from height ``z0`` to ``z1`` as ``segments`` overlapping boxes (convex parts)
    whose inner faces lie ``inner_radius`` from the axis."""
    r = inner_radius + wall / 2
    half_width = r * np.tan(np.pi / segments) + wall / 2     # neighbours overlap: no gaps
    size = [wall, 2 * half_width, z1 - z0]
    for k in range(segments):
        angle = 2 * np.pi * k / segments
        pose = about_z(angle, [r * np.cos(angle), r * np.sin(angle), (z0 + z1) / 2])
        add_box(builder, pose, size, rgb, density=1000.0)


# ----- light_bulb_in ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BulbShape:
    """A bulb standing on its screw base, frame at the base's bottom, z up: a metal base cylinder,
    a neck, and a glass ball whose ``glass_sides``-gon equator band (``band`` high) gives the
    finger pads flat vertical faces to pinch (6.8 cm across, 10.6 cm tall in all)."""
    base_radius: float = 0.0125
    base_top: float = 0.026
    neck_radius: float = 0.0135
    neck_top: float = 0.036
    glass_radius: float = 0.034
    glass_centre: float = 0.072      # glass top at 0.106
    band: float = 0.016
    glass_sides: int = 16

    @property
    def face_period(self) -> float:
        """Yaw between equivalent pinches of the glass (one per pair of opposite faces)."""
        return 2 * np.pi / self.glass_sides


BULB = BulbShape()
BULB_GLASS_RGB, BULB_BASE_RGB = (0.95, 0.95, 0.90), (0.70, 0.70, 0.68)
BULB_FRICTION = 1.0
BULB_SOLVER_ITERATIONS = 40  # PhysX position iterations for the carried bulb (the scene's 15 let it swing in the pinch)


@dataclass(frozen=True)
class HolderShape:
    """A round stand (9.9 cm wide, 2.2 cm tall): a disk with a low collar the bulb's base stands in."""
    radius: float = 0.0495
    height: float = 0.022
    floor: float = 0.018             # the bulb's base rests here
    collar_inner_radius: float = 0.018
    collar_wall: float = 0.004


HOLDER = HolderShape()


@dataclass(frozen=True)
class LampShape:
    """A desk lamp: a foot, a stem and a socket cup on top, frame on the table under its axis.

    The socket's tube (``socket_inner_radius``, 4 mm wider than the bulb's base) runs from its
    floor at ``socket_floor`` to its rim at ``socket_rim``; a seated bulb stands on the floor."""
    foot_radius: float = 0.047       # 9.4 cm wide
    foot_height: float = 0.016
    stem_radius: float = 0.011
    housing_bottom: float = 0.25
    housing_radius: float = 0.024
    socket_floor: float = 0.281
    socket_rim: float = 0.317
    socket_inner_radius: float = 0.0165
    socket_wall: float = 0.004


LAMP = LampShape()
LAMP_RGB, SOCKET_RGB = (0.15, 0.15, 0.17), (0.78, 0.66, 0.35)


def bulb_glass_file() -> str:
    """The glass ball: a convex polyhedron, ``BULB.glass_sides`` around, centred at the origin,
    a sphere of ``BULB.glass_radius`` stretched by a vertical band of ``BULB.band`` at its equator."""
    import trimesh

    def make():
        r, half_band, n = BULB.glass_radius, BULB.band / 2, BULB.glass_sides
        angles = 2 * np.pi * np.arange(n) / n
        points = [[0, 0, r], [0, 0, -r]]
        for latitude in np.deg2rad([-70, -45, -20, 0, 20, 45, 70]):
            ring_r = r * np.cos(latitude)
            z = r * np.sin(latitude)
            heights = (z,) if latitude else (-half_band, half_band)
            for h in heights:
                # the band's edges stay inside the sphere's silhouette: squeeze the band's rings
                radius = ring_r if latitude else np.sqrt(r ** 2 - half_band ** 2)
                points += [[radius * np.cos(a), radius * np.sin(a), h] for a in angles]
        return trimesh.convex.convex_hull(np.asarray(points))

    return cached_mesh_file(f"bulb_glass_v1_{BULB.glass_sides}.obj", make)


def build_bulb(scene, name: str):
    """A dynamic bulb (about 45 g), frame at its base's bottom."""
    builder = scene.create_actor_builder()
    physical = friction_material(BULB_FRICTION)
    glass = sapien.Pose(p=[0, 0, BULB.glass_centre])
    builder.add_convex_collision_from_file(bulb_glass_file(), glass, material=physical, density=250.0)
    builder.add_visual_from_file(bulb_glass_file(), glass, material=material(BULB_GLASS_RGB))
    for radius, z0, z1 in ((BULB.base_radius, 0.0, BULB.base_top), (BULB.neck_radius, BULB.base_top, BULB.neck_top)):
        pose = sapien.Pose(p=[0, 0, (z0 + z1) / 2]) * ALONG_Z
        builder.add_cylinder_collision(pose, radius, (z1 - z0) / 2, material=physical, density=2000.0)
        builder.add_cylinder_visual(pose, radius, (z1 - z0) / 2, material=material(BULB_BASE_RGB))
    builder.initial_pose = sapien.Pose()
    return with_solver_iterations(builder.build(name=name), BULB_SOLVER_ITERATIONS)


def build_holder(scene, name: str):
    """A kinematic bulb stand, frame at its bottom centre (recoloured per episode)."""
    builder = scene.create_actor_builder()
    grey = (0.5, 0.5, 0.5)
    add_cylinder_z(builder, (0, 0, HOLDER.floor / 2), HOLDER.radius, HOLDER.floor / 2, grey)
    add_ring(builder, HOLDER.floor, HOLDER.height, HOLDER.collar_inner_radius, HOLDER.collar_wall, grey, segments=12)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


def build_lamp(scene, name: str = "lamp_base"):
    """A kinematic lamp, frame on the table under its axis."""
    builder = scene.create_actor_builder()
    add_cylinder_z(builder, (0, 0, LAMP.foot_height / 2), LAMP.foot_radius, LAMP.foot_height / 2, LAMP_RGB)
    stem_half = (LAMP.housing_bottom - LAMP.foot_height) / 2
    add_cylinder_z(builder, (0, 0, LAMP.foot_height + stem_half), LAMP.stem_radius, stem_half, LAMP_RGB)
    housing_half = (LAMP.socket_floor - LAMP.housing_bottom) / 2
    add_cylinder_z(builder, (0, 0, LAMP.housing_bottom + housing_half), LAMP.housing_radius, housing_half, LAMP_RGB)
    add_ring(builder, LAMP.socket_floor, LAMP.socket_rim, LAMP.socket_inner_radius, LAMP.socket_wall, SOCKET_RGB)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


# ----- put_money_in_safe -----------------------------------------------------------------------
@dataclass(frozen=True)
class SafeShape:
    """A safe in its own frame: origin on the table under the body's centre, the open front at -x.

    ``shelf_tops`` (bottom, middle, top) are the surfaces the money is put on; the door, open by
    180 degrees about its hinge on the +y front edge, stands flat beside the front face."""
    depth: float = 0.24              # x
    width: float = 0.31              # y
    height: float = 0.494            # the money is sampled on the top
    wall: float = 0.015
    shelf_thickness: float = 0.012
    shelf_tops: tuple = (0.019, 0.164, 0.319)
    door_thickness: float = 0.025

    @property
    def front_x(self) -> float:
        return -self.depth / 2

    @property
    def interior_centre_x(self) -> float:
        return (self.front_x + self.depth / 2 - self.wall) / 2


SAFE = SafeShape()
SAFE_RGB, DOOR_RGB, DIAL_RGB = (0.32, 0.34, 0.37), (0.28, 0.30, 0.33), (0.75, 0.72, 0.60)
MONEY_SIZE = (0.136, 0.066, 0.032)   # length x width x thickness (m)
MONEY_RGB, MONEY_MASS = (0.47, 0.64, 0.42), 0.5
MONEY_FRICTION = 1.0
MONEY_SOLVER_ITERATIONS = 40         # for the pinch holding 0.5 kg by one end (cf. blocks.build_gripped_bar)


def build_safe(scene, name: str = "safe_body"):
    """A kinematic safe: walls, floor, two shelves, a top, and the open door with a dial."""
    s = SAFE
    builder = scene.create_actor_builder()
    hx, hy, w = s.depth / 2, s.width / 2, s.wall
    floor_top, top_bottom = s.shelf_tops[0], s.height - 0.02
    add_box(builder, (0, 0, floor_top / 2), (s.depth, s.width, floor_top), SAFE_RGB)
    add_box(builder, (0, 0, (top_bottom + s.height) / 2), (s.depth, s.width, s.height - top_bottom), SAFE_RGB)
    for y in (-hy + w / 2, hy - w / 2):
        add_box(builder, (0, y, s.height / 2), (s.depth, w, s.height), SAFE_RGB)
    add_box(builder, (hx - w / 2, 0, s.height / 2), (w, s.width, s.height), SAFE_RGB)
    for top in s.shelf_tops[1:]:
        add_box(builder, (0, 0, top - s.shelf_thickness / 2), (s.depth - 2 * w, s.width - 2 * w, s.shelf_thickness),
                SAFE_RGB)
    door_x = s.front_x - s.door_thickness / 2
    add_box(builder, (door_x, 2 * hy, s.height / 2), (s.door_thickness, s.width, s.height - 0.01), DOOR_RGB)
    # Swung 180 deg, the door's outer face (with the dial, a disk along x) now faces +x, backwards.
    builder.add_cylinder_visual(sapien.Pose(p=[door_x + s.door_thickness / 2 + 0.004, 2 * hy, s.height / 2]), 0.03,
                                0.004, material=material(DIAL_RGB))
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)
