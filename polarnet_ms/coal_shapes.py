"""PhysX collision shapes as coal geometry: shared by the planner's collision world
(:mod:`polarnet_ms.planning.collision`) and the success conditions' detection volumes
(:mod:`polarnet_ms.sim.conditions`)."""

from __future__ import annotations

import hashlib

import coal
import numpy as np
import sapien
import sapien.physx as physx

# PhysX capsules and cylinders lie along their local x axis; coal's along z.
_X_FROM_Z = sapien.Pose(q=[np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
_mesh_cache: dict[tuple, object] = {}  # (convex?, vertex hash, triangle count) -> coal geometry


def coal_transform(pose: sapien.Pose) -> coal.Transform3s:
    tf = coal.Transform3s()
    tf.setTranslation(np.asarray(pose.p, dtype=np.float64))
    tf.setRotation(np.asarray(pose.to_transformation_matrix()[:3, :3], dtype=np.float64))
    return tf


def coal_box(half_size) -> coal.Box:
    """A box of half extents ``half_size`` (coal takes full lengths)."""
    return coal.Box(*[float(2 * h) for h in half_size])


def coal_cylinder(radius: float, half_length: float) -> coal.Cylinder:
    """A cylinder along its local z (PhysX's lie along x: see :data:`_X_FROM_Z`)."""
    return coal.Cylinder(float(radius), float(2 * half_length))


def _mesh(vertices: np.ndarray, triangles: np.ndarray, convex: bool):
    model = coal.BVHModelOBBRSS()
    model.beginModel(len(triangles), len(vertices))
    model.addVertices(np.asarray(vertices, dtype=np.float64))
    model.addTriangles(np.asarray(triangles, dtype=np.int64))
    model.endModel()
    if not convex:
        return model
    model.buildConvexRepresentation(False)
    return model.convex


def coal_geometry(shape) -> tuple[object, sapien.Pose] | None:
    """coal geometry of a PhysX collision shape and the pose offset to apply; None for planes."""
    offset = sapien.Pose()
    if isinstance(shape, physx.PhysxCollisionShapeBox):
        return coal_box(shape.half_size), offset
    if isinstance(shape, physx.PhysxCollisionShapeSphere):
        return coal.Sphere(float(shape.radius)), offset
    if isinstance(shape, physx.PhysxCollisionShapeCapsule):
        return coal.Capsule(float(shape.radius), float(2 * shape.half_length)), _X_FROM_Z
    if isinstance(shape, physx.PhysxCollisionShapeCylinder):
        return coal_cylinder(shape.radius, shape.half_length), _X_FROM_Z
    convex = isinstance(shape, physx.PhysxCollisionShapeConvexMesh)
    if not convex and not isinstance(shape, physx.PhysxCollisionShapeTriangleMesh):
        return None
    vertices = np.ascontiguousarray(shape.vertices * shape.scale, dtype=np.float64)
    key = (convex, hashlib.sha1(vertices.tobytes()).hexdigest(), len(shape.triangles))
    if key not in _mesh_cache:  # content-addressed: scenes are rebuilt every episode, meshes repeat
        _mesh_cache[key] = _mesh(vertices, shape.triangles, convex)
    return _mesh_cache[key], offset


def body_shapes(component) -> list[tuple[object, sapien.Pose]]:
    """(coal geometry, pose in the body frame) for each collision shape of a rigid component."""
    out = []
    for shape in component.get_collision_shapes():
        found = coal_geometry(shape)
        if found is not None:
            geom, offset = found
            out.append((geom, shape.local_pose * offset))
    return out
