"""place_wine_at_rack_location, put_groceries_in_cupboard: instructions verbatim (RLBench's task files),
success semantics with objects placed by hand, and the geometry the experts rely on.

Determinism, idle success and expert success of every registered task: test_envs.py, test_experts.py."""

import numpy as np
import pytest
import sapien
from conftest import assert_rigid_in_anchor_frames

from polarnet_ms.sim.poses import task_local, yaw_of
from polarnet_ms.sim.shelves import BOTTLE, CUPBOARD, GROCERIES, RACK
from task_defs.place_wine_at_rack_location import PlaceWineAtRackLocation
from task_defs.put_groceries_in_cupboard import GROCERY_NAMES, PutGroceriesInCupboard, hand_clearance

CLASSES = {cls.task_name: cls for cls in (PlaceWineAtRackLocation, PutGroceriesInCupboard)}
PANDA_OPENING = 0.08   # m between the finger pads, fully open
# RLBench's task files: (options in variation order, description templates)
SPEC = {
    "place_wine_at_rack_location": (["middle", "left", "right"],
                                    ["stack the wine bottle to the %s of the rack",
                                     "slide the bottle onto the %s part of the rack", "put the wine on the %s",
                                     "leave the wine on the %s section of the shelf",
                                     "grasp the bottle and put it away on the %s"]),
    "put_groceries_in_cupboard": (["crackers", "chocolate jello", "strawberry jello", "soup", "tuna", "spam",
                                   "coffee", "mustard", "sugar"],
                                  ["put the %s in the cupboard", "pick up the %s and place it in the cupboard",
                                   "move the %s to the bottom shelf", "put away the %s in the cupboard"]),
}
LYING_ALONG_Y = sapien.Pose(q=[np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # bottle axis z -> task -y


@pytest.mark.parametrize("task", tuple(CLASSES))
def test_variation_count_and_name(task):
    assert (CLASSES[task].task_name, CLASSES[task].variation_count) == (task, len(SPEC[task][0]))


@pytest.mark.parametrize("task,variation", [(t, v) for t, (options, _) in SPEC.items() for v in range(len(options))])
def test_instructions_verbatim(task, variation):
    option, templates = SPEC[task][0][variation], SPEC[task][1]
    assert CLASSES[task].instructions(variation) == [t.replace("%s", option) for t in templates]


def _still(actor):
    actor.set_linear_velocity(np.zeros(3))
    actor.set_angular_velocity(np.zeros(3))


def _settle(base, seconds: float):
    for _ in range(int(seconds * 100)):
        base.scene.step()


def _in_slot(base, slot_x: float) -> sapien.Pose:
    """Bottle pose lying in the slot at ``slot_x`` (task frame), bottom towards the back board."""
    bottom_y = RACK.back_y - 0.03
    return task_local(base.task_pose, (slot_x, bottom_y, RACK.slot_z + 0.005)) * LYING_ALONG_Y


@pytest.mark.parametrize("variation", range(3))
def test_wine_success_only_when_resting_in_the_chosen_slot(make_env, variation):
    env = make_env("place_wine_at_rack_location")
    env.reset(seed=3, options={"variation": variation})
    base = env.unwrapped
    assert not base.success_condition()
    for slot, x in enumerate(RACK.slot_x):
        base.bottle.set_pose(_in_slot(base, x))
        _still(base.bottle)
        _settle(base, 1.0)
        rest = base.task_pose.inv() * base.bottle.pose.sp
        assert abs(rest.p[2] - RACK.slot_z) < 0.005 and abs(rest.p[0] - x) < 0.005  # lies on the plates' edges
        assert base.success_condition() == (slot == variation), (slot, variation)
    beside = task_local(base.task_pose, (RACK.slot_x[variation], RACK.front_y - 0.25, BOTTLE.body_radius))
    base.bottle.set_pose(beside * LYING_ALONG_Y)
    assert not base.success_condition()


def test_wine_bottle_neck_fits_the_gripper_and_slots_are_apart():
    assert 2 * BOTTLE.neck_radius < PANDA_OPENING - 0.03
    gaps = np.diff(sorted(RACK.slot_x))
    # A bottle in one slot never reaches a neighbour's sensor (radius 0.02).
    assert np.all(gaps > BOTTLE.body_radius + 0.02 + 0.02)
    assert RACK.plate_top < RACK.slot_z - BOTTLE.body_radius + 0.01


def test_wine_waypoints_are_fixed_in_the_bottle_and_the_rack_frames(make_env):
    """The neck grasp is one pose in the bottle's frame and the slot poses one pose in the rack's,
    whatever the placement (the approach no longer follows the line from the robot): one mode per variation."""
    env = make_env("place_wine_at_rack_location")
    for variation in range(3):
        assert_rigid_in_anchor_frames(env, variation, seeds=range(4))
        anchors = {wp.name: wp.anchor for wp in env.unwrapped.expert()}
        assert anchors["grasp_neck"] == "wine_bottle" and anchors["into_slot"] == "wine_rack"


def test_every_grocery_fits_between_the_open_fingers():
    assert list(GROCERIES) == SPEC["put_groceries_in_cupboard"][0]
    for name, shape in GROCERIES.items():
        assert shape.size[1] <= 0.07 < PANDA_OPENING, name          # the axis the fingers close on
        assert shape.grasp_height - 0.0095 > 0.005, name              # fingertips stay above the table
        # with the hand at the entry height, the wrist (up to 0.30 m above the TCP) stays under the roof
        entry = CUPBOARD.shelf_z + 0.015 + shape.grasp_height
        assert entry + 0.30 < CUPBOARD.roof_z, name


@pytest.mark.parametrize("variation", [0, 4, 7])
def test_groceries_success_on_the_shelf_not_in_front(make_env, variation):
    env = make_env("put_groceries_in_cupboard")
    env.reset(seed=4, options={"variation": variation})
    base = env.unwrapped
    item, other = base.items[variation], base.items[(variation + 1) % 9]
    assert not base.success_condition()
    shelf = task_local(base.task_pose, (CUPBOARD.front_x + 0.12, 0.0, CUPBOARD.shelf_z + 0.002), 0.3)
    other.set_pose(shelf)  # another item on the shelf does not count
    _still(other)
    assert not base.success_condition()
    item.set_pose(task_local(base.task_pose, (CUPBOARD.front_x + 0.12, 0.12, CUPBOARD.shelf_z + 0.002)))
    _still(item)
    _settle(base, 0.5)
    assert base.success_condition()
    item.set_pose(task_local(base.task_pose, (CUPBOARD.front_x - 0.10, 0.0, CUPBOARD.shelf_z + 0.002)))
    _still(item)
    assert not base.success_condition()  # held in front of the shelf's edge


def _expert_at_reset(base) -> dict:
    """The expert's waypoints for the scene as reset, by name, each with its anchor's pose."""
    entities = {**base.scene.actors, **base.scene.articulations}
    return {wp.name: (wp, entities[wp.anchor].pose.sp) for wp in base.expert()}


def _closing_yaw(pose: sapien.Pose) -> float:
    """Yaw (rad) of a top-down TCP's closing axis (its y) in the frame ``pose`` is expressed in."""
    y = pose.to_transformation_matrix()[:3, 1]
    return float(np.arctan2(y[1], y[0]))


def _spread(angles, period: float) -> float:
    """Largest distance (rad) of ``angles`` modulo ``period`` from the first of them."""
    d = (np.asarray(angles) - angles[0] + period / 2) % period - period / 2
    return float(np.abs(d).max())


def test_groceries_spawn_keeps_the_hand_clear_over_the_target(make_env):
    env = make_env("put_groceries_in_cupboard")
    base = env.unwrapped
    for seed in range(6):
        env.reset(seed=seed)
        target = base.items[base.variation]
        grasp = _expert_at_reset(base)["grasp"][0].pose
        others = [(item.pose.sp.p, GROCERIES[name]) for name, item in zip(GROCERY_NAMES, base.items)
                  if item is not target]
        assert hand_clearance(yaw_of(grasp), grasp.p, others) > 0.005, seed


@pytest.mark.parametrize("variation", [0, 3, 7])   # a box, a can, the bottle
def test_groceries_waypoints_are_rigid_in_the_item_and_the_cupboard(make_env, variation):
    """No grasp flips between scenes: each waypoint is one pose in its anchor's frame, modulo what
    the item's look cannot tell apart (a box turned by pi; a can at any yaw, gripped along the
    cupboard's width)."""
    env = make_env("put_groceries_in_cupboard")
    base = env.unwrapped
    shape = GROCERIES[GROCERY_NAMES[variation]]
    seen = {}
    for seed in range(10):
        env.reset(seed=seed, options={"variation": variation})
        assert base.reset_feasible
        waypoints = _expert_at_reset(base)
        assert [wp.anchor for wp, _ in waypoints.values()] == [base.items[variation].name] * 3 + ["cupboard"] * 2
        for name, (wp, anchor) in waypoints.items():
            seen.setdefault(name, []).append(_closing_yaw(anchor.inv() * wp.pose))
        cupboard = waypoints["into_cupboard"][1]
        seen.setdefault("grasp_in_cupboard", []).append(_closing_yaw(cupboard.inv() * waypoints["grasp"][0].pose))
    for name in ("before_cupboard", "into_cupboard"):
        assert _spread(seen[name], 2 * np.pi) < np.deg2rad(0.5), name
    if shape.kind == "can":
        assert _spread(seen["grasp_in_cupboard"], 2 * np.pi) < np.deg2rad(0.5)   # no turn
    else:
        assert _spread(seen["grasp"], np.pi) < np.deg2rad(0.5)                   # across the item's y
        turns = np.asarray(seen["grasp_in_cupboard"]) - seen["into_cupboard"][0]
        assert np.all(np.abs((turns + np.pi) % (2 * np.pi) - np.pi) <= np.pi / 2 + 1e-6)   # the nearer of the two
