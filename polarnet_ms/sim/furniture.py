"""Static furniture the tasks stand things in or on: the chest of drawers (open_drawer, put_item_in_drawer),
the shape sorter box (place_shape_in_shape_sorter) and the peg base with its pillars (insert_onto_square_peg).

As elsewhere in :mod:`polarnet_ms.sim`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, colours RGB in [0, 1], poses SAPIEN (wxyz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import ALONG_Y, WOOD, add_box, add_region, geometry_key

DRAWER_WOOD = (0.86, 0.81, 0.74)
HANDLE_GREY = (0.35, 0.35, 0.35)


# ----- chest of drawers --------------------------------------------------------------------------
@dataclass
class ChestOfDrawers:
    """A fixed frame with three drawers on prismatic joints along +y (the front faces +y).

    Joint i (0 bottom, 1 middle, 2 top) opens 0 -> ``travel`` metres toward +y.
    ``handles[i]`` is the handle bar centre in the drawer link's frame.
    """
    articulation: object
    drawers: list
    handles: list

    def handle_pose(self, i: int) -> sapien.Pose:
        return self.drawers[i].pose.sp * sapien.Pose(p=self.handles[i])


def build_chest_of_drawers(scene, name: str = "chest", width: float = 0.38, depth: float = 0.38,
                           height: float = 0.38, legs: float = 0.087,
                           drawer_centres_z=(0.163, 0.283, 0.403), drawer_size=(0.368, 0.357, 0.112),
                           handle_standoff: float = 0.035, travel: float = 0.30) -> ChestOfDrawers:
    wall = 0.01
    b = scene.create_articulation_builder()
    b.initial_pose = sapien.Pose()
    root = b.create_link_builder()
    root.set_name(f"{name}_frame")
    hw, hd = width / 2, depth / 2
    z0, z1 = legs, legs + height
    for x in (-hw + wall / 2, hw - wall / 2):  # side walls
        add_box(root, (x, 0, (z0 + z1) / 2), (wall, depth, height), WOOD)
    add_box(root, (0, -hd + wall / 2, (z0 + z1) / 2), (width, wall, height), WOOD)  # back
    add_box(root, (0, 0, z1 - wall / 2), (width, depth, wall), WOOD)  # top
    add_box(root, (0, 0, z0 + wall / 2), (width, depth, wall), WOOD)  # bottom
    for x in (-hw + 0.02, hw - 0.02):  # legs
        for y in (-hd + 0.02, hd - 0.02):
            add_box(root, (x, y, legs / 2), (0.03, 0.03, legs), WOOD)
    sw, sd, sh = drawer_size
    dw, dd, dh = (s / 2 for s in drawer_size)
    drawers, handles = [], []
    for i, zc in enumerate(drawer_centres_z):
        link = b.create_link_builder(root)
        link.set_name(f"{name}_drawer_{i}")
        link.set_joint_name(f"{name}_drawer_joint_{i}")
        # Drawer link frame: centre of its front panel's back face at q = 0.
        link.set_joint_properties("prismatic", limits=[[0.0, travel]],
                                  pose_in_parent=sapien.Pose(p=[0, hd - wall, zc]) * ALONG_Y,
                                  pose_in_child=ALONG_Y, friction=0.0, damping=2.0)
        add_box(link, (0, wall / 2, 0), (width - 0.004, wall, sh + 0.008), DRAWER_WOOD)  # front panel
        add_box(link, (0, -dd, -dh + wall / 2), (sw - 2 * wall, sd, wall), DRAWER_WOOD, density=300)  # floor
        for x in (-dw + wall, dw - wall):
            add_box(link, (x, -dd, 0), (wall, sd, sh * 0.8), DRAWER_WOOD, density=300)
        add_box(link, (0, -2 * dd + wall, 0), (sw - 2 * wall, wall, sh * 0.8), DRAWER_WOOD, density=300)
        handle = np.array([0.0, wall + handle_standoff, 0.0])
        add_box(link, handle, (0.12, 0.016, 0.016), HANDLE_GREY)  # bar along x
        for x in (-0.05, 0.05):
            add_box(link, (x, wall + handle_standoff / 2, 0), (0.012, handle_standoff, 0.012), HANDLE_GREY)
        drawers.append(link)
        handles.append(handle)
    articulation = b.build(name=name, fix_root_link=True)
    links = {link.name: link for link in articulation.links}
    return ChestOfDrawers(articulation, [links[f"{name}_drawer_{i}"] for i in range(len(drawer_centres_z))], handles)


# ----- the sorter box ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SorterBox:
    """A closed box: a top plate ``size`` square and ``plate`` thick whose top is ``top`` above
    the table, on four walls ``wall`` thick."""
    size: float = 0.20
    top: float = 0.13
    plate: float = 0.01
    wall: float = 0.01
    rgb: tuple = (0.92, 0.92, 0.9)


SORTER = SorterBox()


def build_shape_sorter(scene, name: str, holes: list[np.ndarray], box: SorterBox = SORTER):
    """A static sorter box, its frame on the table under the plate's centre; ``holes`` are
    footprints in that frame, cut through the plate."""
    builder = scene.create_actor_builder()
    half = box.size / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    key = f"sorter_plate_{geometry_key(square, [box.top, box.plate], *holes)}"
    add_region(builder, key, square, holes, box.top - box.plate, box.top, box.rgb)
    wall_h = box.top - box.plate
    for sign in (-1, 1):
        add_box(builder, (sign * (half - box.wall / 2), 0, wall_h / 2), (box.wall, box.size, wall_h), box.rgb)
        add_box(builder, (0, sign * (half - box.wall / 2), wall_h / 2), (box.size - 2 * box.wall, box.wall, wall_h),
                box.rgb)
    builder.initial_pose = sapien.Pose()
    return builder.build_static(name=name)


# ----- the peg base ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PegBase:
    """A base plate ``base`` (x, y, z) with square pillars ``pillar`` (x, y, z) standing on it at
    ``pillar_x`` along its length."""
    base: tuple = (0.40, 0.10, 0.02)
    pillar: tuple = (0.025, 0.025, 0.12)
    pillar_x: tuple = (-0.125, 0.0, 0.125)
    rgb: tuple = (0.55, 0.55, 0.55)


PEG = PegBase()


def build_peg_base(scene, name: str, peg: PegBase = PEG):
    """(base, [pillars]): static actors, the base's frame on the table under its centre, each
    pillar's on the base top under the pillar's axis (recoloured one by one)."""
    base = scene.create_actor_builder()
    add_box(base, (0, 0, peg.base[2] / 2), peg.base, peg.rgb)
    base.initial_pose = sapien.Pose()
    pillars = []
    for k in range(len(peg.pillar_x)):
        builder = scene.create_actor_builder()
        add_box(builder, (0, 0, peg.pillar[2] / 2), peg.pillar, peg.rgb)
        builder.initial_pose = sapien.Pose()
        pillars.append(builder.build_static(name=f"{name}_pillar{k}"))
    return base.build_static(name=name), pillars
