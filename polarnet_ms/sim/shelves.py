"""Builders of the shelf tasks (place_wine_at_rack_location, put_groceries_in_cupboard): a wine
bottle and a three-slot wine rack; a cupboard on legs and nine grocery items.

As in :mod:`polarnet_ms.sim.builders`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, colours RGB in [0, 1], poses SAPIEN (wxyz). Hollow or curved
bodies are compounds of convex pieces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import ALONG_Z, WOOD, add_box, add_cylinder_z, friction_material, material, with_solver_iterations
from .meshes import cached_mesh_file


# ----- place_wine_at_rack_location ------------------------------------------------------------
@dataclass(frozen=True)
class BottleShape:
    """A wine bottle, its frame at the bottom's centre, axis +z: a body cylinder, a conical
    shoulder and a neck cylinder (RLBench: about 6 cm wide, 24.7 cm tall)."""
    body_radius: float = 0.03
    body_top: float = 0.165
    neck_radius: float = 0.0135
    shoulder_top: float = 0.195
    height: float = 0.247
    mass: float = 0.15               # kg (light: the pads hold the neck by friction alone)
    friction: float = 1.0


BOTTLE = BottleShape()
BOTTLE_GREEN = (0.08, 0.30, 0.14)


def _bottle_profile() -> np.ndarray:
    """(N, 2) (radius, z) outline of the bottle, bottom to lip, for a surface of revolution."""
    b = BOTTLE
    return np.array([[0.0, 0.0], [b.body_radius, 0.0], [b.body_radius, b.body_top],
                     [b.neck_radius, b.shoulder_top], [b.neck_radius, b.height - 0.008],
                     [b.neck_radius + 0.0015, b.height - 0.006], [b.neck_radius + 0.0015, b.height],
                     [0.0, b.height]])


def _frustum(r0: float, r1: float, z0: float, z1: float, sections: int = 16):
    import trimesh

    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    points = np.vstack([np.column_stack([r0 * ring, np.full(sections, z0)]),
                        np.column_stack([r1 * ring, np.full(sections, z1)])])
    return trimesh.convex.convex_hull(points)


def build_wine_bottle(scene, name: str = "wine_bottle", solver_position_iterations: int = 40):
    """A dynamic bottle (convex parts: body and neck cylinders, shoulder frustum) with one
    revolved visual mesh (240 triangles). The island it is in is solved with at least
    ``solver_position_iterations`` PhysX position iterations, as for other carried objects: held by
    its neck, the pinch must resist the bottle's weight 13 cm away."""
    import trimesh

    b = BOTTLE
    builder = scene.create_actor_builder()
    body_volume = np.pi * b.body_radius ** 2 * b.body_top
    neck_volume = np.pi * b.neck_radius ** 2 * (b.height - b.shoulder_top)
    shoulder = _frustum(b.body_radius, b.neck_radius, b.body_top, b.shoulder_top)
    density = b.mass / (body_volume + neck_volume + shoulder.volume)
    physical = friction_material(b.friction)
    builder.add_cylinder_collision(sapien.Pose(p=[0, 0, b.body_top / 2]) * ALONG_Z, b.body_radius, b.body_top / 2,
                                   material=physical, density=density)
    neck_half = (b.height - b.shoulder_top) / 2
    builder.add_cylinder_collision(sapien.Pose(p=[0, 0, b.shoulder_top + neck_half]) * ALONG_Z, b.neck_radius,
                                   neck_half, material=physical, density=density)
    builder.add_convex_collision_from_file(cached_mesh_file("wine_shoulder_v1.obj", lambda: shoulder),
                                           material=physical, density=density)
    visual = cached_mesh_file("wine_bottle_v1.obj", lambda: trimesh.creation.revolve(_bottle_profile(), sections=20))
    builder.add_visual_from_file(visual, material=material(BOTTLE_GREEN))
    builder.initial_pose = sapien.Pose()
    return with_solver_iterations(builder.build(name=name), solver_position_iterations)


@dataclass(frozen=True)
class RackShape:
    """A wooden wine rack in the task frame (z = 0 the table top): three slots along y.

    Each slot is a pair of upright plates (``plate`` thick in x, ``front_y`` .. ``back_y`` long,
    tops at ``plate_top``) ``2 * half_gap`` apart on two cross beams; a bottle lies on the plates'
    inner top edges with its axis at ``slot_z``. A back board stops bottles pushed in too far.
    """
    slot_x: tuple = (0.051, 0.170, -0.065)   # middle, left, right (RLBench order)
    slot_z: float = 0.113
    front_y: float = 0.155
    back_y: float = 0.395
    plate: float = 0.01
    half_gap: float = 0.02
    beam_top: float = 0.04

    @property
    def plate_top(self) -> float:
        return self.slot_z - float(np.sqrt(BOTTLE.body_radius ** 2 - self.half_gap ** 2))

    @property
    def x_range(self) -> tuple[float, float]:
        return min(self.slot_x) - 0.06, max(self.slot_x) + 0.06


RACK = RackShape()
RACK_WOOD = (0.55, 0.36, 0.20)


def build_wine_rack(scene, name: str = "wine_rack"):
    """A kinematic rack: two cross beams, a pair of plates per slot, a back board, two end posts."""
    r = RACK
    builder = scene.create_actor_builder()
    x0, x1 = r.x_range
    cx = (x0 + x1) / 2
    for y in (r.front_y + 0.015, r.back_y - 0.015):
        add_box(builder, (cx, y, r.beam_top / 2), (x1 - x0, 0.03, r.beam_top), RACK_WOOD)
    plate = (r.plate, r.back_y - r.front_y, r.plate_top - r.beam_top)
    for x in r.slot_x:
        for side in (-1, 1):
            add_box(builder, (x + side * (r.half_gap + r.plate / 2), (r.front_y + r.back_y) / 2,
                              (r.beam_top + r.plate_top) / 2), plate, WOOD)
    top = r.slot_z + BOTTLE.body_radius + 0.01
    add_box(builder, (cx, r.back_y + 0.005, top / 2), (x1 - x0, 0.01, top), RACK_WOOD)
    for x in (x0 + 0.01, x1 - 0.01):
        add_box(builder, (x, (r.front_y + r.back_y) / 2, top / 2), (0.02, r.back_y - r.front_y, top), RACK_WOOD)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)


# ----- put_groceries_in_cupboard --------------------------------------------------------------
@dataclass(frozen=True)
class GroceryShape:
    """A grocery item standing upright, its frame at its bottom's centre, x its long axis.

    ``kind``: "box" (``size`` = x, y, z edge lengths), "can" (``size`` = diameter, diameter,
    height) or "bottle" (a box body ``size`` with a ``cap`` (radius, height) on top). Every item is
    at most 7 cm across its y axis, so the Panda's fingers (8 cm apart when open) close across it.
    """
    kind: str
    size: tuple[float, float, float]
    rgb: tuple[float, float, float]
    mass: float
    cap: tuple[float, float] = (0.0, 0.0)

    @property
    def half_xy(self) -> tuple[float, float]:
        return self.size[0] / 2, self.size[1] / 2

    @property
    def grasp_height(self) -> float:
        """Where the TCP (between the pad centres) holds it, above its bottom: 2 cm under the
        body's top, or half way up a short item (the fingertips reach 9.5 mm past the TCP)."""
        return self.size[2] - min(0.02, self.size[2] / 2)


# RLBench order (`rlbench/tasks/put_groceries_in_cupboard.py`). Sizes are ours (RLBench's models are
# unavailable): YCB-like items
# scaled to the Panda's 8 cm opening.
GROCERIES = {
    "crackers": GroceryShape("box", (0.12, 0.05, 0.14), (0.85, 0.27, 0.12), 0.20),
    "chocolate jello": GroceryShape("box", (0.085, 0.035, 0.07), (0.42, 0.24, 0.12), 0.10),
    "strawberry jello": GroceryShape("box", (0.075, 0.03, 0.06), (0.92, 0.38, 0.48), 0.08),
    "soup": GroceryShape("can", (0.064, 0.064, 0.095), (0.80, 0.10, 0.10), 0.25),
    "tuna": GroceryShape("can", (0.064, 0.064, 0.034), (0.25, 0.50, 0.80), 0.12),
    "spam": GroceryShape("box", (0.095, 0.05, 0.085), (0.18, 0.28, 0.62), 0.25),
    "coffee": GroceryShape("can", (0.068, 0.068, 0.12), (0.22, 0.16, 0.12), 0.25),
    "mustard": GroceryShape("bottle", (0.085, 0.05, 0.12), (0.95, 0.80, 0.10), 0.20, cap=(0.012, 0.012)),
    "sugar": GroceryShape("box", (0.09, 0.04, 0.135), (0.95, 0.94, 0.86), 0.25),
}
GROCERY_FRICTION = 0.8
LID_GREY = (0.70, 0.70, 0.72)


def build_grocery(scene, name: str):
    """A dynamic grocery item ``GROCERIES[name]`` (actor name with ``_`` for spaces)."""
    shape = GROCERIES[name]
    builder = scene.create_actor_builder()
    w, d, h = shape.size
    physical = friction_material(GROCERY_FRICTION)
    cap_r, cap_h = shape.cap
    volume = w * d * h if shape.kind != "can" else np.pi * (w / 2) ** 2 * h
    density = shape.mass / (volume + np.pi * cap_r ** 2 * cap_h)
    if shape.kind == "can":
        pose = sapien.Pose(p=[0, 0, h / 2]) * ALONG_Z
        builder.add_cylinder_collision(pose, w / 2, h / 2, material=physical, density=density)
        builder.add_cylinder_visual(pose, w / 2, h / 2, material=material(shape.rgb))
        add_cylinder_z(builder, (0, 0, h + 0.0005), w / 2 - 0.003, 0.0005, LID_GREY, collision=False)
    else:
        add_box(builder, (0, 0, h / 2), [w, d, h], shape.rgb, density=density, friction=physical)
    if cap_h > 0:
        pose = sapien.Pose(p=[0, 0, h + cap_h / 2]) * ALONG_Z
        builder.add_cylinder_collision(pose, cap_r, cap_h / 2, material=physical, density=density)
        builder.add_cylinder_visual(pose, cap_r, cap_h / 2, material=material((0.85, 0.15, 0.10)))
    builder.initial_pose = sapien.Pose()
    return builder.build(name=name.replace(" ", "_"))


@dataclass(frozen=True)
class CupboardShape:
    """An open-fronted wooden cupboard on four legs, in the task frame (z = 0 the table top); its
    front faces -x. The bottom shelf (its floor) is ``shelf_z`` above the table; the interior is
    ``interior_height`` tall, room for the hand, wrist and forearm above an item set on the shelf.
    The roof and the sides stand ``recess`` behind the shelf's front edge, clear of the Panda's hand
    at its start pose (at the roof's height, up to 3.2 cm behind the shelf's front for the placements
    the workspace allows: a roof flush with the front touched it in every scene). Its back is open above a
    ``back_lip`` tall rail, so the
    front camera (behind it) sees through."""
    front_x: float = 0.08
    depth: float = 0.26
    half_width: float = 0.23
    shelf_z: float = 0.30
    interior_height: float = 0.46
    board: float = 0.015
    back_lip: float = 0.04
    recess: float = 0.05

    @property
    def back_x(self) -> float:
        return self.front_x + self.depth

    @property
    def roof_z(self) -> float:
        return self.shelf_z + self.interior_height


CUPBOARD = CupboardShape()
CUPBOARD_WOOD = (0.80, 0.70, 0.55)


def build_cupboard(scene, name: str = "cupboard"):
    """A kinematic cupboard: floor (the bottom shelf), roof and two sides (set back by ``recess``), a
    back lip and four legs."""
    c = CUPBOARD
    builder = scene.create_actor_builder()
    cx, t = (c.front_x + c.back_x) / 2, c.board
    add_box(builder, (cx, 0, c.shelf_z - t / 2), (c.depth, 2 * c.half_width, t), CUPBOARD_WOOD)        # shelf
    box_x = cx + c.recess / 2
    add_box(builder, (box_x, 0, c.roof_z + t / 2), (c.depth - c.recess, 2 * c.half_width, t), CUPBOARD_WOOD)  # roof
    for y in (-c.half_width + t / 2, c.half_width - t / 2):
        add_box(builder, (box_x, y, (c.shelf_z + c.roof_z) / 2), (c.depth - c.recess, t, c.roof_z - c.shelf_z + 2 * t),
                CUPBOARD_WOOD)
    add_box(builder, (c.back_x - t / 2, 0, c.shelf_z + c.back_lip / 2), (t, 2 * c.half_width, c.back_lip),
            CUPBOARD_WOOD)
    leg_z = (c.shelf_z - t) / 2
    for x in (c.front_x + 0.015, c.back_x - 0.015):
        for y in (-c.half_width + 0.015, c.half_width - 0.015):
            add_box(builder, (x, y, leg_z), (0.03, 0.03, c.shelf_z - t), CUPBOARD_WOOD)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)
