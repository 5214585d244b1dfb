"""The shape tasks: place_shape_in_shape_sorter and insert_onto_square_peg.

Instructions of every variation against RLBench's task files, the geometry that
lets the physical act succeed (each shape drops through its own hole and not through the others',
the ring slides over a pillar only when square to it), colours and success semantics.
Determinism, idle success and expert success of every registered task: test_envs.py, test_experts.py;
``make_env`` is conftest's (one env per task for the session).
"""

import numpy as np
import pytest
import sapien
from conftest import assert_one_mode

import task_defs.insert_onto_square_peg as peg_task
import task_defs.place_shape_in_shape_sorter as sorter_task
from polarnet_ms.maniskill_structs import entities, rigid_body
from polarnet_ms.sim.furniture import PEG, SORTER
from polarnet_ms.sim.polygons import convex_pieces
from polarnet_ms.sim.poses import task_local
from polarnet_ms.sim.shapes import RING, SORTER_SHAPES

SORTER_ENV, PEG_ENV = sorter_task.PlaceShapeInShapeSorter, peg_task.InsertOntoSquarePeg
# RLBench's colour list (rlbench/const.py), variation order
COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]
SHAPE_NAMES = ["cube", "cylinder", "triangular prism", "star", "moon"]   # RLBench's place_shape_in_shape_sorter.py
SETTLE = 200  # physics steps (2 s) for a dropped object to come to rest


def _rgb(actor) -> tuple:
    body = entities(actor)[0].find_component_by_type(sapien.render.RenderBodyComponent)
    return tuple(round(float(c), 3) for c in body.render_shapes[0].parts[0].material.base_color[:3])


def _settle(base, steps=SETTLE):
    for _ in range(steps):
        base.scene.step()


def _place(actor, pose):
    actor.set_pose(pose)
    actor.set_linear_velocity(np.zeros(3))
    actor.set_angular_velocity(np.zeros(3))


# ----- place_shape_in_shape_sorter ------------------------------------------------------------------
def test_sorter_instructions_verbatim():
    assert SORTER_ENV.variation_count == 5 and SORTER_ENV.task_name == "place_shape_in_shape_sorter"
    templates = ["put the %s in the shape sorter", "pick up the %s and put it in the sorter",
                 "place the %s into its slot in the shape sorter", "slot the %s into the shape sorter"]
    for variation, shape in enumerate(SHAPE_NAMES):
        assert SORTER_ENV.instructions(variation) == [t.replace("%s", shape) for t in templates]


def _polygon_area(p):
    return 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def test_convex_pieces_tile_the_plate_and_the_shapes():
    half = SORTER.size / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    holes = [sorter_task.hole_footprint(name) for name in SHAPE_NAMES]
    cases = [(square, holes)] + [(shape.footprint, []) for shape in SORTER_SHAPES.values()]
    for outer, inner in cases:
        pieces = convex_pieces(outer, inner)
        area = _polygon_area(outer) - sum(_polygon_area(h) for h in inner)
        assert sum(_polygon_area(p) for p in pieces) == pytest.approx(area, rel=1e-6)
        for p in pieces:   # counter-clockwise and convex
            edges = np.roll(p, -1, axis=0) - p
            assert np.all(np.cross(edges, np.roll(edges, -1, axis=0)) > -1e-12)


def test_sorter_plate_has_every_convex_piece(make_env):
    """SAPIEN silently drops a convex piece it cannot cook: the plate must have them all (+4 walls)."""
    env = make_env(SORTER_ENV.task_name)
    env.reset(seed=0)
    half = SORTER.size / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    pieces = convex_pieces(square, [sorter_task.hole_footprint(name) for name in SHAPE_NAMES])
    assert len(rigid_body(env.unwrapped.sorter).get_collision_shapes()) == len(pieces) + 4


def _drop_over_hole(env, shape_index: int, hole: str, yaw_offset: float = 0.0) -> bool:
    """Stand the shape flat 3 mm above ``hole``'s drop point (the hole's yaw + ``yaw_offset``), the
    others out of the way; let it fall; return whether it ended inside the sorter."""
    env.reset(seed=0, options={"variation": shape_index})
    base = env.unwrapped
    for k, actor in enumerate(base.shapes):
        _place(actor, task_local(base.task_pose, (-0.15 + 0.075 * k, 0.2, 0.03)))
    x, y, yaw = sorter_task.HOLES[hole]
    height = SORTER_SHAPES[SHAPE_NAMES[shape_index]].height
    _place(base.shapes[shape_index],
           task_local(base.task_pose, (x, y, SORTER.top + height / 2 + 0.003), yaw + yaw_offset))
    _settle(base)
    return bool(base.success_condition())


@pytest.mark.parametrize("shape", range(5))
def test_each_shape_drops_through_its_own_hole_only(make_env, shape):
    env = make_env(SORTER_ENV.task_name)
    name = SHAPE_NAMES[shape]
    period = SORTER_SHAPES[name].period
    assert _drop_over_hole(env, shape, name)
    assert _drop_over_hole(env, shape, name, period if period < 2 * np.pi else 0.0)  # a symmetric turn
    for other in SHAPE_NAMES:
        if other != name:
            for yaw in (0.0, np.pi / 3, 2 * np.pi / 3):
                assert not _drop_over_hole(env, shape, other, yaw), (name, other, yaw)


def test_shapes_do_not_drop_through_their_hole_turned(make_env):
    """The holes fit their shapes closely: turned off the symmetry, a shape stays on the plate."""
    env = make_env(SORTER_ENV.task_name)
    for shape, name in enumerate(SHAPE_NAMES):
        period = SORTER_SHAPES[name].period
        if period > 0.5:   # all but the 24-sided cylinder
            assert not _drop_over_hole(env, shape, name, period / 2), name


def test_sorter_success_is_inside_the_box(make_env):
    env = make_env(SORTER_ENV.task_name)
    env.reset(seed=1, options={"variation": 3})
    base = env.unwrapped
    star = base.shapes[3]
    height = SORTER_SHAPES["star"].height
    assert not base.success_condition()
    for xyz, expected in [((0.0, -0.15, height / 2), True),                         # on the table inside
                          ((0.0, -0.15 + 0.07, 0.08), True),
                          ((0.0, 0.0, height / 2), False),                            # beside the sorter
                          ((0.0, -0.10, SORTER.top + height / 2 + 0.001), False)]:   # on the plate
        _place(star, task_local(base.task_pose, xyz))
        assert bool(base.success_condition()) == expected, xyz
    other = base.shapes[0]   # another shape inside does not count
    _place(star, task_local(base.task_pose, (0.0, 0.0, height / 2)))
    _place(other, task_local(base.task_pose, (0.0, -0.15, 0.03)))
    assert not base.success_condition()


def test_sorter_shapes_spawn_on_their_boundary(make_env):
    env = make_env(SORTER_ENV.task_name)
    for seed in range(5):
        env.reset(seed=seed)
        base = env.unwrapped
        local = np.array([(base.task_pose.inv() * actor.pose.sp).p for actor in base.shapes])
        (cx, cy), (hx, hy) = sorter_task.BOUNDARY_CENTRE, sorter_task.BOUNDARY_HALF
        assert np.all(np.abs(local[:, 0] - cx) <= hx) and np.all(np.abs(local[:, 1] - cy) <= hy)
        gaps = np.linalg.norm(local[:, None, :2] - local[None, :, :2], axis=-1) + np.eye(5)
        assert gaps.min() >= sorter_task.MIN_DISTANCE
        assert [_rgb(actor) for actor in base.shapes] == [SORTER_SHAPES[n].rgb for n in SHAPE_NAMES]


def _closing_yaw(pose: sapien.Pose) -> float:
    """Yaw (rad) of a top-down TCP's closing axis (its y) in the frame ``pose`` is expressed in."""
    y = pose.to_transformation_matrix()[:3, 1]
    return float(np.arctan2(y[1], y[0]))


def _spread(angles, period: float) -> float:
    """Largest distance (rad) of ``angles`` modulo ``period`` from the first of them."""
    d = (np.asarray(angles) - angles[0] + period / 2) % period - period / 2
    return float(np.abs(d).max())


@pytest.mark.parametrize("shape", [0, 3, 4])   # the cube, the star, the moon
def test_sorter_grasp_is_rigid_in_the_shape_and_drop_in_the_sorter(make_env, shape):
    """No grasp flips between scenes: the grasp is one pose in the shape's frame modulo the shape's
    symmetry (grasps its look cannot tell apart), the drop one pose in the sorter's frame."""
    env = make_env(SORTER_ENV.task_name)
    base = env.unwrapped
    name = SHAPE_NAMES[shape]
    spec = SORTER_SHAPES[name]
    grasps, drops, turns = [], [], []
    for seed in range(10):
        env.reset(seed=seed, options={"variation": shape})
        assert base.reset_feasible
        entities = base.scene.actors
        waypoints = {wp.name: wp for wp in base.expert()}
        assert [wp.anchor for wp in waypoints.values()] == [name.replace(" ", "_")] * 3 + ["shape_sorter"] * 2
        grasp, drop = waypoints["grasp"], waypoints["drop"]
        in_shape = entities[grasp.anchor].pose.sp.inv() * grasp.pose
        in_sorter = entities[drop.anchor].pose.sp.inv() * drop.pose
        grasps.append((_closing_yaw(in_shape), in_shape.p))
        drops.append((_closing_yaw(in_sorter), in_sorter.p))
        turns.append(_closing_yaw(drop.pose) - _closing_yaw(grasp.pose))
    assert _spread([y for y, _ in grasps], spec.period) < np.deg2rad(0.5)
    assert np.ptp([np.linalg.norm(p[:2]) for _, p in grasps]) < 1e-4 and np.ptp([p[2] for _, p in grasps]) < 1e-4
    assert _spread([y for y, _ in drops], 2 * np.pi) < np.deg2rad(0.5)
    assert np.ptp([p for _, p in drops], axis=0).max() < 1e-4
    # the symmetric grasp chosen is the one with the smallest turn to the hole
    assert np.all(np.abs((np.asarray(turns) + np.pi) % (2 * np.pi) - np.pi) <= spec.period / 2 + 1e-6)


# ----- insert_onto_square_peg -----------------------------------------------------------------------
def test_peg_instructions_verbatim():
    assert PEG_ENV.variation_count == 20 and PEG_ENV.task_name == "insert_onto_square_peg"
    for variation, colour in enumerate(COLOUR_NAMES):
        assert PEG_ENV.instructions(variation) == [f"put the ring on the {colour} spoke",
                                                   f"slide the ring onto the {colour} colored spoke",
                                                   f"place the ring onto the {colour} spoke"]


def test_peg_target_pillar_is_random_and_coloured(make_env):
    from polarnet_ms.sim.colors import COLORS

    env = make_env(PEG_ENV.task_name)
    targets = set()
    for seed in range(12):
        variation = seed % 20
        env.reset(seed=seed, options={"variation": variation})
        base = env.unwrapped
        targets.add(base.target)
        colours = [_rgb(p) for p in base.pillars]
        assert colours[base.target] == tuple(round(c, 3) for c in COLORS[variation][1])
        others = [c for k, c in enumerate(colours) if k != base.target]
        assert len(set(others)) == 2 and colours[base.target] not in others
    assert targets == {0, 1, 2}


def _drop_ring(env, pillar: int, yaw_offset: float, shift=(0.0, 0.0)) -> bool:
    """Hold the ring level 1 cm above ``pillar``'s top, turned ``yaw_offset`` from square and moved
    ``shift`` (task x, y); let it fall; return whether the task's success holds."""
    env.reset(seed=2, options={"variation": 4})
    base = env.unwrapped
    base.target = pillar
    x = PEG.pillar_x[pillar] + shift[0]
    top = PEG.base[2] + PEG.pillar[2]
    _place(base.ring, task_local(base.task_pose, (x, peg_task.BASE_Y + shift[1], top + 0.01), yaw_offset))
    _settle(base)
    return bool(base.success_condition())


def test_ring_slides_over_a_pillar_only_when_square(make_env):
    env = make_env(PEG_ENV.task_name)
    env.reset(seed=2, options={"variation": 4})
    target = env.unwrapped.target
    play = (RING.inner - PEG.pillar[0]) / 2
    assert _drop_ring(env, target, 0.0)
    assert _drop_ring(env, target, np.pi / 2 + np.deg2rad(8))           # within the play: turned ...
    assert _drop_ring(env, target, 0.0, (0.7 * play, -0.7 * play))     # ... or off the axis
    assert not _drop_ring(env, target, np.pi / 4)        # the pillar's diagonal is wider than the hole
    assert not _drop_ring(env, (target + 1) % 3, 0.0)    # over another pillar: not the target's detectors


def test_peg_success_needs_the_ring_round_the_target_pillar(make_env):
    env = make_env(PEG_ENV.task_name)
    env.reset(seed=3, options={"variation": 9})
    base = env.unwrapped
    assert not base.success_condition()
    x = PEG.pillar_x[base.target]
    on_base = PEG.base[2] + RING.height / 2
    _place(base.ring, task_local(base.task_pose, (x, peg_task.BASE_Y, on_base)))
    assert base.success_condition()
    _place(base.ring, task_local(base.task_pose, (x + 0.05, peg_task.BASE_Y, on_base)))   # beside it
    assert not base.success_condition()
    _place(base.ring, task_local(base.task_pose, (x, peg_task.BASE_Y, 0.125)))            # high on the pillar
    assert not base.success_condition()


def test_peg_grasp_follows_the_layout_and_the_carry_the_pillar(make_env):
    """The grasp closes on the ring's face pair nearer the task's x with the TCP's x axis within 45 deg
    of the task's -y (towards the pillars), never chosen by the robot's frame; the two poses over the
    pillar are one pose in the target pillar's frame."""
    env = make_env(PEG_ENV.task_name)
    over = {}
    for seed in range(10):
        env.reset(seed=seed, options={"variation": seed % 20})
        base = env.unwrapped
        waypoints = {wp.name: wp for wp in base.expert()}
        grasp = waypoints["grasp"]
        assert grasp.anchor == base.ring.name
        hand = grasp.pose.to_transformation_matrix()[:3, :3]
        in_ring = (base.ring.pose.sp.inv() * grasp.pose).to_transformation_matrix()[:3, :3]
        towards_pillars = -base.task_pose.to_transformation_matrix()[:3, 1]
        assert hand[2, 2] < -0.999 and np.max(np.abs(in_ring[:2, 1])) > 0.999   # down, across two faces
        assert hand[:, 0] @ towards_pillars >= np.cos(np.pi / 4) - 1e-3, seed
        for name in ("above_pillar", "release"):
            wp = waypoints[name]
            assert wp.anchor == base.pillars[base.target].name
            pillar = base.scene.actors[wp.anchor].pose.sp
            over.setdefault(name, []).append(pillar.inv() * wp.pose)
    for poses in over.values():
        assert_one_mode(poses)
