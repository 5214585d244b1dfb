"""The SAPIEN objects behind ManiSkill's Actor and Link structs: the one place that reads their private fields.

ManiSkill 3.0.1 wraps every actor and link in a struct that manages one SAPIEN object per parallel sub-scene,
and exposes those objects only as the dataclass fields ``_objs`` (an Actor's entities; a Link's PhysX link
components) and ``_bodies`` (their PhysX rigid-body components); no public accessor returns them. We need
the components themselves (solver iterations, coal shapes, grasp checks, recolouring), and run one scene per
process (``num_envs=1``), so element 0 is the object. Should ManiSkill rename these fields, this module is
what changes. (A scene's sensors, by contrast, are public: ``env.scene.sensors``.)
"""

from __future__ import annotations


def rigid_body(struct):
    """The PhysX rigid-body component of a one-scene Actor or Link (a Link's is its articulation link)."""
    return struct._bodies[0]


def rigid_bodies(struct) -> list:
    """Every PhysX rigid-body component an Actor or Link struct manages."""
    return list(struct._bodies)


def entities(entity_like) -> list:
    """The SAPIEN entities of an Actor or Link struct, or ``[entity_like]`` for a SAPIEN entity itself."""
    objs = getattr(entity_like, "_objs", [entity_like])
    return [o.entity if hasattr(o, "entity") else o for o in objs]
