"""light_bulb_in and put_money_in_safe: instructions verbatim (RLBench's light_bulb_in.py, put_money_in_safe.py),
success rules
checked with objects put in place by hand, and the geometry the experts rely on.

Determinism, idle success and expert success of every registered task: test_envs.py, test_experts.py."""

import numpy as np
import pytest
import sapien
from conftest import assert_rigid_in_anchor_frames

from polarnet_ms.sim.hand import pitched_grasp
from polarnet_ms.sim.lamp_and_safe import BULB, HOLDER, LAMP, MONEY_SIZE, SAFE
from polarnet_ms.sim.poses import task_local
from task_defs.light_bulb_in import LAMP_XY, SENSOR_HEIGHT, SENSOR_Z0, LightBulbIn
from task_defs.put_money_in_safe import PutMoneyInSafe

COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]
SPEC = {  # RLBench's task files: (options in variation order, description templates)
    LightBulbIn: (COLOUR_NAMES,
                  ["screw in the %s light bulb", "screw the light bulb from the %s holder into the lamp",
                   "pick up the light bulb from the %s stand, lift it up to just above the lamp, then screw it down "
                   "into the lamp in a clockwise fashion",
                   "put the light bulb from the %s casing into the lamp"]),
    PutMoneyInSafe: (["bottom", "middle", "top"],
                     ["put the money away in the safe on the %s shelf", "leave the money on the %s shelf on the safe",
                      "place the stack of bank notes on the %s shelf of the safe"]),
}
PANDA_OPENING = 0.08   # both fingers fully open (m)


@pytest.mark.parametrize("cls", list(SPEC), ids=lambda c: c.task_name)
def test_instructions_verbatim_for_every_variation(cls):
    options, templates = SPEC[cls]
    assert cls.variation_count == len(options)
    for variation, option in enumerate(options):
        assert cls.instructions(variation) == [t.replace("%s", option) for t in templates]


def _place(actor, pose: sapien.Pose) -> None:
    actor.set_pose(pose)
    actor.set_linear_velocity(np.zeros(3))
    actor.set_angular_velocity(np.zeros(3))


def _settle(base, steps: int = 40) -> None:
    for _ in range(steps):
        base.scene.step()


# ----- light_bulb_in -------------------------------------------------------------------------------
def test_bulb_fits_the_socket_and_the_fingers():
    assert BULB.base_radius < BULB.neck_radius < LAMP.socket_inner_radius            # slides into the tube
    assert BULB.base_radius < HOLDER.collar_inner_radius                            # and into the stand
    assert LAMP.socket_rim - LAMP.socket_floor < BULB.glass_centre - np.sqrt(
        BULB.glass_radius ** 2 - LAMP.socket_inner_radius ** 2)                     # the glass clears the rim
    across_faces = 2 * BULB.glass_radius * np.cos(BULB.face_period / 2)
    assert across_faces < PANDA_OPENING - 0.01                                      # >= 5 mm per side to spare
    # RLBench's sensor: a seated base reaches into it; a bulb standing on the rim would not.
    assert SENSOR_Z0 < LAMP.socket_floor < SENSOR_Z0 + SENSOR_HEIGHT < LAMP.socket_rim


@pytest.mark.parametrize("where, expected", [("seated", True), ("above_rim", False), ("beside", False)])
def test_light_bulb_success_when_put_in_by_hand(make_env, where, expected):
    env = make_env("light_bulb_in")
    env.reset(seed=3, options={"variation": 4})
    base = env.unwrapped
    lamp = task_local(base.task_pose, (*LAMP_XY, 0.0))
    at = {"seated": (0.0, 0.0, LAMP.socket_floor), "above_rim": (0.0, 0.0, LAMP.socket_rim + 0.001),
          "beside": (0.10, 0.0, 0.0)}[where]
    _place(base.target, lamp * sapien.Pose(p=at))
    if where != "above_rim":   # held just above the socket: the rule at that pose, before it drops in
        _settle(base)
    assert bool(base.success_condition()) is expected


def test_other_bulb_in_the_socket_is_not_success(make_env):
    env = make_env("light_bulb_in")
    env.reset(seed=3, options={"variation": 5})
    base = env.unwrapped
    other = next(b for b in base.bulbs if b is not base.target)
    _place(other, task_local(base.task_pose, (*LAMP_XY, LAMP.socket_floor)))
    _settle(base)
    assert not base.success_condition()


def test_bulbs_stand_in_their_stands_at_reset(make_env):
    env = make_env("light_bulb_in")
    for seed in range(3):
        env.reset(seed=seed)
        base = env.unwrapped
        for holder, bulb in zip(base.holders, base.bulbs):
            offset = holder.pose.sp.inv() * bulb.pose.sp
            np.testing.assert_allclose(offset.p, [0.0, 0.0, HOLDER.floor], atol=2e-3)
            assert bulb.pose.sp.to_transformation_matrix()[2, 2] > 0.999   # upright


@pytest.mark.parametrize("variation", [0, 1])   # the target is bulb_phys0, bulb_phys1
def test_light_bulb_waypoints_are_rigid_in_the_bulb_and_lamp_frames(make_env, variation):
    """Grasp and lift in the target bulb's frame, the moves over the lamp and the screw in the lamp's; the
    round lamp's frame points from the target's stand to the lamp, and the hand pinches two glass faces."""
    env = make_env("light_bulb_in")
    assert_rigid_in_anchor_frames(env, variation)
    base = env.unwrapped
    lamp, stand = base.lamp.pose.sp, base.holders[variation % 2].pose.sp
    towards = (lamp.p - stand.p)[:2] / np.linalg.norm((lamp.p - stand.p)[:2])
    assert np.dot(lamp.to_transformation_matrix()[:2, 0], towards) > np.cos(np.deg2rad(2))
    grasp = next(wp for wp in base.expert() if wp.name == "grasp_bulb")
    in_bulb = base.target.pose.sp.inv() * grasp.pose
    closing = in_bulb.to_transformation_matrix()[:2, 1]            # the fingers close along the tool's y
    face = np.arctan2(closing[1], closing[0]) / BULB.face_period   # face normals at (k + 1/2) periods
    assert abs(face - np.floor(face) - 0.5) < 0.01


# ----- put_money_in_safe ---------------------------------------------------------------------------
def test_shelves_run_bottom_middle_top():
    assert list(SAFE.shelf_tops) == sorted(SAFE.shelf_tops)
    assert PutMoneyInSafe.instructions(0)[0].endswith("bottom shelf")
    assert PutMoneyInSafe.instructions(2)[0].endswith("top shelf")


def test_money_fits_the_fingers_and_the_shelves():
    assert MONEY_SIZE[1] < PANDA_OPENING - 0.01       # pinched across its width, >= 5 mm per side to spare
    clear = [SAFE.shelf_tops[1] - SAFE.shelf_thickness - SAFE.shelf_tops[0],
             SAFE.shelf_tops[2] - SAFE.shelf_thickness - SAFE.shelf_tops[1],
             SAFE.height - 0.02 - SAFE.shelf_tops[2]]
    assert min(clear) > 0.12                          # the flat, pitched hand fits between shelves
    assert MONEY_SIZE[0] < SAFE.depth - SAFE.wall      # lengthwise through the front


def test_pitched_grasp_is_a_rotation_pitched_down():
    pose = pitched_grasp([0.1, 0.2, 0.3], np.array([1.0, 1.0, 0.0]), np.deg2rad(30.0))
    frame = pose.to_transformation_matrix()[:3, :3]
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-6)           # SAPIEN poses are float32
    assert np.isclose(np.linalg.det(frame), 1.0, atol=1e-6)
    np.testing.assert_allclose(frame[:, 2], [np.cos(np.pi / 6) / np.sqrt(2)] * 2 + [-0.5], atol=1e-6)  # approach
    assert abs(frame[2, 1]) < 1e-6 and frame[2, 0] > 0    # fingers close horizontally; tool x upward


@pytest.mark.parametrize("shelf", [0, 1, 2])
def test_money_success_only_on_the_chosen_shelf(make_env, shelf):
    env = make_env("put_money_in_safe")
    env.reset(seed=7, options={"variation": 1})
    base = env.unwrapped
    safe = base.safe.pose.sp
    _place(base.money, safe * sapien.Pose(p=[SAFE.interior_centre_x, 0.0, SAFE.shelf_tops[shelf] + MONEY_SIZE[2] / 2
                                             + 0.002]))
    _settle(base)
    assert bool(base.success_condition()) is (shelf == 1)


def test_money_lies_on_the_safe_at_reset(make_env):
    env = make_env("put_money_in_safe")
    for seed in range(3):
        env.reset(seed=seed)
        base = env.unwrapped
        on_top = base.safe.pose.sp.inv() * base.money.pose.sp
        assert abs(on_top.p[2] - (SAFE.height + MONEY_SIZE[2] / 2)) < 2e-3
        assert abs(on_top.p[0]) < 0.12 and abs(on_top.p[1]) < 0.155
        assert not base.success_condition()


def test_money_waypoints_are_fixed_in_the_notes_and_the_safe_frames(make_env):
    """The grasp is one pose in the notes' frame and the put-in one pose in the safe's, whatever the
    placement and the notes' yaw on the safe: one mode per variation."""
    env = make_env("put_money_in_safe")
    for v in range(3):
        assert_rigid_in_anchor_frames(env, v, seeds=range(4))
        anchors = {wp.name: wp.anchor for wp in env.unwrapped.expert()}
        assert anchors["grasp"] == "dollar_stack" and anchors["on_shelf"] == "safe_body"
