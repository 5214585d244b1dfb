"""Primitive builders shared by tasks: coloured boxes and cylinders, extruded regions, spring buttons.

Everything is built at the origin; tasks place objects relative to ``env.task_pose`` in
``init_episode``. Sizes are metres; colours RGB in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from ..maniskill_structs import entities, rigid_bodies
from .meshes import cached_mesh_file
from .polygons import region_meshes
from .poses import about_y, about_z

WOOD = (0.72, 0.62, 0.48)

# Joint frame: a prismatic joint moves along its frame's +x.
ALONG_Y = about_z(np.pi / 2)    # x -> +y
ALONG_Z = about_y(-np.pi / 2)   # x -> +z


def material(rgb) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*rgb, 1.0])


def friction_material(friction: float) -> sapien.physx.PhysxMaterial:
    """A PhysX material with static = dynamic ``friction`` and no restitution."""
    return sapien.physx.PhysxMaterial(friction, friction, 0.0)


def add_box(builder, at, size, rgb=None, collision: bool = True, density: float = 500.0,
            friction: float | sapien.physx.PhysxMaterial | None = None) -> None:
    """A box of full edge lengths ``size`` (3,), as :func:`build_box` and every task constant take it (SAPIEN's
    shapes take half extents: converted here), at ``at`` (a pose, or a centre point) in an actor or link
    builder's frame: collision unless ``collision`` is False, of ``density`` kg/m^3 and ``friction`` (a
    coefficient, static = dynamic, or a PhysX material; None: the scene's default, 0.3), and a visual of colour
    ``rgb`` unless it is None."""
    pose = at if isinstance(at, sapien.Pose) else sapien.Pose(p=np.asarray(at, dtype=np.float64))
    half_size = [float(s) / 2 for s in size]
    if collision:
        physical = friction if friction is None or isinstance(friction, sapien.physx.PhysxMaterial) \
            else friction_material(friction)
        builder.add_box_collision(pose, half_size, material=physical, density=density)
    if rgb is not None:
        builder.add_box_visual(pose, half_size, material=material(rgb))


def build_box(scene, name: str, size, rgb, body: str = "dynamic", density: float = 500.0,
              mass: float | None = None, friction: float | None = None, collision: bool = True,
              at=(0.0, 0.0, 0.0), initial_pose: sapien.Pose | None = None):
    """A one-box actor of full edge lengths ``size`` (3,) (see :func:`add_box`): ``body`` "dynamic", "static"
    or "kinematic"; ``mass`` (kg, uniform) replaces ``density``; the box sits at ``at`` in the actor's frame,
    the actor at ``initial_pose`` (default the origin)."""
    if mass is not None:
        density = mass / float(np.prod(np.asarray(size, dtype=np.float64)))
    builder = scene.create_actor_builder()
    add_box(builder, at, size, rgb, collision=collision, density=density, friction=friction)
    builder.initial_pose = sapien.Pose() if initial_pose is None else initial_pose
    build = {"dynamic": builder.build, "static": builder.build_static, "kinematic": builder.build_kinematic}[body]
    return build(name=name)


def add_cylinder_z(builder, centre, radius, half_height, rgb, collision: bool = True) -> None:
    """A cylinder whose axis is world/link z (SAPIEN's cylinders lie along x)."""
    pose = sapien.Pose(p=np.asarray(centre, dtype=np.float64)) * ALONG_Z
    if collision:
        builder.add_cylinder_collision(pose, radius, half_height)
    builder.add_cylinder_visual(pose, radius, half_height, material=material(rgb))


def with_solver_iterations(actor, iterations: int):
    """``actor``, with PhysX solving the island it is in (it and a hand holding it) with at least ``iterations``
    position iterations: the scene's 15 leave the pinch between the pads under-converged, and a carried
    object creeps in the grip."""
    for body in rigid_bodies(actor):
        body.set_solver_position_iterations(iterations)
    return actor


def add_region(builder, key: str, outer, holes, z0: float, z1: float, rgb, density: float = 1000.0) -> None:
    """Visual and convex collision pieces of an extruded region; ``key`` names the cached mesh
    files and must change with the geometry."""
    import trimesh

    made = {}

    def meshes():
        if not made:
            made["visual"], made["pieces"] = region_meshes(outer, holes, z0, z1)
        return made["visual"], made["pieces"]

    visual = cached_mesh_file(f"{key}_visual.obj", lambda: meshes()[0])
    collision = cached_mesh_file(f"{key}_pieces.obj", lambda: trimesh.Scene(meshes()[1]))
    builder.add_visual_from_file(visual, material=material(rgb))
    builder.add_multiple_convex_collisions_from_file(collision, density=density)


def geometry_key(*arrays) -> str:
    """A short digest of ``arrays`` (rounded to 0.1 um) naming an :func:`add_region` mesh file."""
    import hashlib

    digest = hashlib.sha1(b"".join(np.round(np.asarray(a, dtype=np.float64), 7).tobytes() for a in arrays))
    return digest.hexdigest()[:12]


def set_color(entity_like, rgb) -> None:
    """Recolour every render shape of an actor or link (ManiSkill struct or SAPIEN entity)."""
    for entity in entities(entity_like):
        body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
        for shape in body.render_shapes:
            for part in shape.parts:
                part.material.set_base_color([*rgb, 1.0])


@dataclass
class Button:
    """A static coloured base with a round cap on a spring (prismatic joint along z).

    The cap's top is at ``CAP_TOP_AT_ZERO + q`` above the base's bottom; q starts at ``REST``.
    """
    articulation: object
    base: object
    cap: object

    REST = 0.003
    LIMITS = (-0.007, 0.003)
    CAP_TOP_AT_ZERO = 0.023


BUTTON_STIFFNESS = 6000.0  # N/m, the cap's spring


def build_button(scene, name: str, base_size=(0.10, 0.10, 0.021), cap_radius=0.028,
                 cap_rgb=(1.0, 0.0, 0.0)) -> Button:
    b = scene.create_articulation_builder()
    b.initial_pose = sapien.Pose()
    base = b.create_link_builder()
    base.set_name(f"{name}_base")
    add_box(base, (0, 0, base_size[2] / 2), base_size, (0.5, 0.5, 0.5))
    cap = b.create_link_builder(base)
    cap.set_name(f"{name}_cap")
    cap.set_joint_name(f"{name}_joint")
    cap_half = 0.006
    cap.set_joint_properties("prismatic", limits=[list(Button.LIMITS)],
                             pose_in_parent=sapien.Pose(p=[0, 0, Button.CAP_TOP_AT_ZERO]) * ALONG_Z,
                             pose_in_child=ALONG_Z, friction=0.0, damping=0.0)
    add_cylinder_z(cap, (0, 0, -cap_half), cap_radius, cap_half, cap_rgb)
    articulation = b.build(name=name, fix_root_link=True)
    joint = articulation.active_joints[0]
    # Stiff enough that gravity sags the ~30 g cap by 0.05 mm (m g / k), far below the 1 mm press
    # threshold; damped near critically (2 sqrt(k m) ~ 27 N s/m).
    joint.set_drive_properties(stiffness=BUTTON_STIFFNESS, damping=25.0, force_limit=250.0)
    joint.set_drive_target(Button.REST)
    links = {link.name: link for link in articulation.links}
    return Button(articulation, links[f"{name}_base"], links[f"{name}_cap"])
