"""Builders shared by the kitchen-style tasks (put_item_in_drawer, turn_tap, close_jar,
meat_off_grill): small dynamic items, a two-handled tap, jars with a cap lid, a grill with meat.

As in :mod:`polarnet_ms.sim.builders`, everything is built at the origin and placed by the task's
``init_episode``; sizes are metres, colours RGB in [0, 1], poses SAPIEN (wxyz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from .builders import ALONG_Z, add_box, add_cylinder_z, build_box, material
from .meshes import cached_mesh_file
from .poses import about_z


def build_box_item(scene, name: str, size: float, rgb, mass: float):
    """A dynamic cube of edge ``size`` and ``mass`` kg, its frame at its centre."""
    return build_box(scene, name, [size] * 3, rgb, density=mass / size ** 3,
                     initial_pose=sapien.Pose(p=[0, 0, size / 2]))


# ----- turn_tap -------------------------------------------------------------------------------
CHROME = (0.78, 0.79, 0.82)


@dataclass
class Tap:
    """A faucet with two lever handles on revolute joints about z (joint 0 left at +y, 1 right).

    Each lever is a bar along its link's x through the joint axis; ``grasp_height`` is the TCP
    height (above the tap's base) that puts the fingertips on the bar's lower part.
    """
    articulation: object
    handles: list

    SIDE_Y = (0.11, -0.11)          # handle axes in the tap frame (m)
    AXIS_TOP = 0.115                 # top of the fixed posts, where the joints sit
    BAR_Z, BAR_SIZE = 0.137, (0.10, 0.018, 0.016)   # lever bar centre height and edge lengths
    grasp_height = BAR_Z + 0.005


def build_tap(scene, name: str = "tap", limits=((0.0, 2.1), (-2.1, 0.0))) -> Tap:
    """Base plate 0.08 x 0.30 x 0.02 m, a 17 cm spout column with its arm along -x, two posts and
    levers; ``limits[i]`` is handle i's range (rad), left opening anticlockwise seen from above."""
    b = scene.create_articulation_builder()
    b.initial_pose = sapien.Pose()
    root = b.create_link_builder()
    root.set_name(f"{name}_body")
    add_box(root, (0, 0, 0.01), (0.08, 0.30, 0.02), CHROME)
    add_cylinder_z(root, (0, 0, 0.095), 0.022, 0.075, CHROME)              # column, z 0.02 .. 0.17
    add_box(root, (-0.06, 0, 0.158), (0.12, 0.024, 0.024), CHROME)         # spout arm
    add_box(root, (-0.112, 0, 0.135), (0.02, 0.02, 0.03), CHROME)          # nozzle
    handles = []
    for side, y in enumerate(Tap.SIDE_Y):
        add_cylinder_z(root, (0, y, (0.02 + Tap.AXIS_TOP) / 2), 0.01, (Tap.AXIS_TOP - 0.02) / 2, CHROME)
        link = b.create_link_builder(root)
        link.set_name(f"{name}_handle_{side}")
        link.set_joint_name(f"{name}_joint_{side}")
        # Link frame on the joint axis at the post's top; revolute joints turn about frame x -> z.
        link.set_joint_properties("revolute", limits=[list(limits[side])],
                                  pose_in_parent=sapien.Pose(p=[0, y, Tap.AXIS_TOP]) * ALONG_Z,
                                  pose_in_child=ALONG_Z, friction=0.02, damping=0.3)
        bar_local_z = Tap.BAR_Z - Tap.AXIS_TOP
        add_cylinder_z(link, (0, 0, (bar_local_z - Tap.BAR_SIZE[2] / 2) / 2), 0.007,
                       (bar_local_z - Tap.BAR_SIZE[2] / 2) / 2, CHROME)             # hub
        add_box(link, (0, 0, bar_local_z), Tap.BAR_SIZE, CHROME)                    # lever bar
        cap = (0.8, 0.1, 0.1) if side == 0 else (0.1, 0.2, 0.8)                    # hot / cold marks
        add_cylinder_z(link, (0, 0, bar_local_z + Tap.BAR_SIZE[2] / 2 + 0.001), 0.006, 0.001, cap, collision=False)
        handles.append(link)
    articulation = b.build(name=name, fix_root_link=True)
    links = {link.name: link for link in articulation.links}
    return Tap(articulation, [links[f"{name}_handle_{i}"] for i in range(2)])


# ----- close_jar ------------------------------------------------------------------------------
@dataclass(frozen=True)
class JarShape:
    """A jar with a cap lid; heights relative to the jar's frame, which sits ``frame_z`` above the
    table (RLBench: 0.051). The lid is a disk over a skirt that slips over the neck with
    ``lid_radius - skirt_wall - neck_radius`` (4.5 mm) of radial play and rests with its disk on
    the neck's rim."""
    frame_z: float = 0.051
    body_radius: float = 0.045       # 9 cm wide
    body_top: float = 0.035
    neck_radius: float = 0.024
    neck_top: float = 0.057          # 10.8 cm above the table
    lid_radius: float = 0.0325       # 6.5 cm across
    lid_height: float = 0.02
    lid_disk: float = 0.006
    skirt_wall: float = 0.004


JAR = JarShape()
LID_WHITE = (1.0, 1.0, 1.0)


def build_jar(scene, name: str):
    """A (kinematic) jar: body and neck cylinders, its frame ``JAR.frame_z`` above its bottom."""
    builder = scene.create_actor_builder()
    bottom = -JAR.frame_z
    add_cylinder_z(builder, (0, 0, (bottom + JAR.body_top) / 2), JAR.body_radius, (JAR.body_top - bottom) / 2,
                   (1.0, 1.0, 1.0))
    add_cylinder_z(builder, (0, 0, (JAR.body_top + JAR.neck_top) / 2), JAR.neck_radius,
                   (JAR.neck_top - JAR.body_top) / 2, (1.0, 1.0, 1.0))
    builder.initial_pose = sapien.Pose(p=[0, 0, JAR.frame_z])
    return builder.build_kinematic(name=name)


def build_lid(scene, name: str, segments: int = 16):
    """A dynamic cap lid, its frame at its centre: a disk on top, a skirt of ``segments`` boxes
    (convex parts) around the neck."""
    builder = scene.create_actor_builder()
    half_h = JAR.lid_height / 2
    add_cylinder_z(builder, (0, 0, half_h - JAR.lid_disk / 2), JAR.lid_radius, JAR.lid_disk / 2, LID_WHITE)
    skirt_half_h = (JAR.lid_height - JAR.lid_disk) / 2
    r = JAR.lid_radius - JAR.skirt_wall / 2
    half_width = r * np.tan(np.pi / segments) + JAR.skirt_wall / 2   # adjacent boxes overlap: no gaps
    for k in range(segments):
        angle = 2 * np.pi * k / segments
        pose = about_z(angle, [r * np.cos(angle), r * np.sin(angle), -half_h + skirt_half_h])
        add_box(builder, pose, [JAR.skirt_wall, 2 * half_width, JAR.lid_height - JAR.lid_disk], LID_WHITE,
                density=500.0)
    builder.initial_pose = sapien.Pose(p=[0, 0, half_h])
    return builder.build(name=name)


# ----- meat_off_grill -------------------------------------------------------------------------
# Two opposite faces of :func:`unit_sphere_file` are horizontal, this far below and above its centre.
SPHERE_FACE_DEPTH = 0.98225


def unit_sphere_file() -> str:
    """A unit icosphere (162 vertices) turned so that two opposite faces are horizontal (at
    ``SPHERE_FACE_DEPTH`` from the centre); scaled per axis it is the convex collision and visual mesh
    of an ellipsoid that rests level on its bottom face (a vertex or edge down, it rolls over by 5-15
    deg as it settles, differently from scene to scene)."""
    import trimesh
    from scipy.spatial.transform import Rotation

    def make():
        mesh = trimesh.creation.icosphere(subdivisions=2)
        normal = trimesh.creation.icosahedron().face_normals[0]     # the centre of a subdivided face
        turn, _ = Rotation.align_vectors([[0.0, 0.0, -1.0]], [normal])
        transform = np.eye(4)
        transform[:3, :3] = turn.as_matrix()
        return mesh.apply_transform(transform)

    return cached_mesh_file("unit_icosphere_face_down_v1.obj", make)


def add_ellipsoid(builder, centre, half_size, rgb, density: float = 1000.0) -> None:
    pose, scale = sapien.Pose(p=np.asarray(centre, dtype=np.float64)), tuple(float(h) for h in half_size)
    builder.add_convex_collision_from_file(unit_sphere_file(), pose, scale, density=density)
    builder.add_visual_from_file(unit_sphere_file(), pose, scale, material=material(rgb))


@dataclass(frozen=True)
class MeatShape:
    """An ellipsoid of meat, its frame at the ellipsoid's centre, long axis along x."""
    half_size: tuple[float, float, float]
    rgb: tuple[float, float, float]
    bone: bool = False               # a drumstick's bone: a capsule out of the -x end

    @property
    def rest_height(self) -> float:
        """Height of the centre over the surface the meat lies on (level, on its mesh's bottom face)."""
        return self.half_size[2] * SPHERE_FACE_DEPTH

    @property
    def grasp_above_centre(self) -> float:
        """TCP height over the centre that puts the fingertips (9.5 mm past it) 4 mm above the bottom."""
        return -self.rest_height + 0.004 + 0.0095


MEATS = {
    "chicken": MeatShape((0.045, 0.026, 0.022), (0.85, 0.58, 0.30), bone=True),   # 9 x 5.2 x 4.4 cm + bone
    "steak": MeatShape((0.05, 0.033, 0.011), (0.55, 0.17, 0.12)),                  # 10 x 6.6 x 2.2 cm
}


def build_meat(scene, name: str):
    shape = MEATS[name]
    builder = scene.create_actor_builder()
    add_ellipsoid(builder, (0, 0, 0), shape.half_size, shape.rgb)
    if shape.bone:
        pose = sapien.Pose(p=[-shape.half_size[0] - 0.008, 0, 0])
        builder.add_capsule_collision(pose, 0.007, 0.016, density=1000.0)
        builder.add_capsule_visual(pose, 0.007, 0.016, material=material((0.95, 0.92, 0.85)))
    builder.initial_pose = sapien.Pose(p=[0, 0, shape.rest_height])
    return builder.build(name=name)


@dataclass(frozen=True)
class GrillShape:
    """A charcoal grill on legs with a side shelf, in the task frame (z = 0 the table top).

    The grate (0.24 x 0.36 m) is centred at the origin; the shelf at the same height spans
    ``shelf_y`` on the -y side.
    """
    top: float = 0.285               # grate and shelf surface height
    half_x: float = 0.12
    half_y: float = 0.18
    box_depth: float = 0.09          # firebox height under the grate
    shelf_y: tuple[float, float] = (-0.40, -0.185)


GRILL = GrillShape()
GRILL_BLACK, GRATE_SILVER, SHELF_WOOD = (0.12, 0.12, 0.13), (0.6, 0.6, 0.62), (0.55, 0.4, 0.26)


def build_grill(scene, name: str = "grill"):
    """A kinematic grill: firebox with a flat grate (bars drawn on it), four legs, a side shelf."""
    g = GRILL
    builder = scene.create_actor_builder()
    box_bottom = g.top - g.box_depth
    add_box(builder, (0, 0, (box_bottom + g.top) / 2), (2 * g.half_x, 2 * g.half_y, g.box_depth), GRILL_BLACK)
    for x in np.linspace(-g.half_x + 0.02, g.half_x - 0.02, 9):    # grate bars, visual only
        add_box(builder, (x, 0, g.top + 0.001), (0.008, 2 * g.half_y - 0.02, 0.002), GRATE_SILVER,
                collision=False)
    for x in (-g.half_x + 0.015, g.half_x - 0.015):
        for y in (-g.half_y + 0.015, g.half_y - 0.015):
            add_box(builder, (x, y, box_bottom / 2), (0.024, 0.024, box_bottom), GRILL_BLACK)
    (y0, y1), shelf_t = g.shelf_y, 0.02
    add_box(builder, (0, (y0 + y1) / 2, g.top - shelf_t / 2), (2 * g.half_x, y1 - y0, shelf_t), SHELF_WOOD)
    for x in (-g.half_x + 0.015, g.half_x - 0.015):
        add_box(builder, (x, y0 + 0.015, (g.top - shelf_t) / 2), (0.024, 0.024, g.top - shelf_t), GRILL_BLACK)
    builder.initial_pose = sapien.Pose()
    return builder.build_kinematic(name=name)
