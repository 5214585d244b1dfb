"""The cup tasks: stack_cups and place_cups (RLBench's stack_cups.py, place_cups.py).

Every variation's instructions against the spec, and the geometric facts the experts rely on:
cups really nest, a mug's handle really hangs on a spoke. Determinism, idle success and expert
success of every registered task: test_envs.py, test_experts.py.
"""

import gymnasium as gym
import numpy as np
import pytest
import sapien
from conftest import assert_one_mode, waypoints_in_anchor_frames

import task_defs.place_cups as place_cups
import task_defs.stack_cups as stack_cups
from polarnet_ms.sim.cups import CUP, MUG, MUG_TREE

# RLBench's colour list (rlbench/const.py), variation order
COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]
SETTLE_S = 3.0


@pytest.fixture(scope="module")
def make_env():
    cache = {}

    def get(cls):
        if cls not in cache:
            cache[cls] = gym.make(cls.env_id, obs_mode="state", sim_backend="physx_cpu")
        return cache[cls]

    yield get
    for env in cache.values():
        env.close()


def simulate(base, seconds: float) -> None:
    for _ in range(int(seconds * base.sim_freq)):
        base.scene.step()


def place(actor, pose: sapien.Pose) -> None:
    actor.set_pose(pose)
    actor.set_linear_velocity(np.zeros(3))
    actor.set_angular_velocity(np.zeros(3))


# ----- stack_cups -------------------------------------------------------------------------------
def test_stack_cups_instructions_verbatim():
    cls = stack_cups.StackCups
    assert cls.task_name == "stack_cups" and cls.variation_count == 20
    templates = ["stack the other cups on top of the %s cup", "place two of the cups onto the odd cup out",
                 "put the remaining two cups on top of the %s cup", "pick up and set the cups down into the %s cup",
                 "create a stack of cups with the %s cup as its base",
                 "keeping the %s cup on the table, stack the other two onto it"]
    for variation, colour in enumerate(COLOUR_NAMES):
        assert cls.instructions(variation) == [t.replace("%s", colour) for t in templates]


def test_cup_geometry_leaves_room_to_nest_and_to_pinch():
    assert 0.001 < CUP.nest_clearance < 0.004          # a few mm between nested cones
    assert CUP.rim_radius * 2 == pytest.approx(0.094)  # RLBench's 9.4 cm cup
    assert CUP.band_thickness < 0.08                   # the open fingers straddle the band


def test_cups_dropped_into_each_other_nest_and_count_as_stacked(make_env):
    env = make_env(stack_cups.StackCups)
    env.reset(seed=4, options={"variation": 7})
    base = env.unwrapped
    cup1, cup2, cup3 = (base.cups[n] for n in ("cup1", "cup2", "cup3"))
    assert not base.success_condition()
    for lower, upper, turn in ((cup2, cup1, 0.3), (cup1, cup3, -0.5)):
        below = lower.pose.sp
        above = below.p + [0.003, -0.002, CUP.nest_step + 0.01]     # 1 cm above its rest, 3.6 mm off-axis
        place(upper, sapien.Pose(above, [np.cos(turn / 2), 0, 0, np.sin(turn / 2)]))
        simulate(base, 1.0)
        rel = lower.pose.sp.inv() * upper.pose.sp
        assert rel.p[2] == pytest.approx(CUP.nest_step, abs=0.002)     # resting on its ledge, inside
        assert np.linalg.norm(rel.p[:2]) < CUP.nest_clearance + 0.002
    assert base.success_condition()
    # cup3 beside the stack instead: no longer in cup2
    place(cup3, sapien.Pose(cup2.pose.sp.p + [0.0, 0.12, 0.0]))
    simulate(base, 0.5)
    assert not base.success_condition()


def test_stack_cups_grasps_keep_one_finger_order_and_the_carry_its_yaw(make_env):
    """The cup looks the same from every side: the grasp's side comes from the layout, but the hand
    always pinches the band with its closing axis pointing in toward the cup's axis (no flip by pi
    between scenes), and the carried cup goes over and into cup2 without turning."""
    env = make_env(stack_cups.StackCups)
    base = env.unwrapped
    for seed in range(10):
        scene = waypoints_in_anchor_frames(env, seed, seed % 20)
        assert [name for name, _ in scene] == ["above_cup", "grasp_rim", "lift", "above_base", "release", "back_up",
                                               "above_cup", "grasp_rim", "lift", "above_base", "release"]
        anchors = [wp.anchor for wp in base.expert()]
        assert anchors == ["cup1"] * 3 + ["cup2"] * 3 + ["cup3"] * 3 + ["cup2"] * 2
        world = [wp.pose for wp in base.expert()]
        for first in (0, 6):
            grasp = scene[first + 1][1]                    # in the grasped cup's frame
            radial = grasp.p[:2] / np.linalg.norm(grasp.p[:2])
            axes = grasp.to_transformation_matrix()[:3, :3]
            assert np.linalg.norm(grasp.p[:2]) == pytest.approx(CUP.band_mid_radius, abs=1e-4)
            assert grasp.p[2] == pytest.approx(CUP.height - stack_cups.GRASP_BELOW_RIM, abs=1e-4)
            assert axes[2, 2] < -0.999                     # top-down
            assert axes[:2, 1] @ radial < -0.999           # closing axis (TCP y) pointing in, toward the axis
            cup2_side = world[first + 3: first + 5]
            for pose in cup2_side:                         # no turn while carried
                assert 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(pose.q, world[first + 1].q)))))) < 0.1


# ----- place_cups -------------------------------------------------------------------------------
def test_place_cups_instructions_verbatim():
    cls = place_cups.PlaceCups
    assert cls.task_name == "place_cups" and cls.variation_count == 3
    assert cls.instructions(0) == ["place 1 cup on the cup holder", "pick up one cup and put it on the mug tree",
                                   "move 1 mug from the table to the cup holder",
                                   "pick up one cup and slide its handle onto a spoke on the mug holder"]
    for variation in (1, 2):
        n = variation + 1
        assert cls.instructions(variation) == [
            f"place {n} cups on the cup holder", f"pick up {n} cups and place them on the holder",
            f"move {n} cups from the table to the mug tree",
            f"pick up {n} mugs and slide their handles onto the cup holder spokes"]


def test_handle_hole_takes_the_spoke():
    (r0, r1), (z0, z1) = MUG.hole_radial, MUG.hole_z
    assert r1 - r0 > 2 * MUG_TREE.spoke_radius + 0.005
    assert z1 - z0 > 2 * MUG_TREE.spoke_radius / np.cos(MUG_TREE.spoke_slant) + place_cups.HANG_GAP


def test_mug_hung_on_a_spoke_stays_and_counts(make_env):
    env = make_env(place_cups.PlaceCups)
    env.reset(seed=5, options={"variation": 1})
    base = env.unwrapped
    mug0, mug1 = base.mugs[:2]
    assert not base.success_condition()
    place(mug0, base.hanging_pose(0))           # at rest under spoke 0
    simulate(base, SETTLE_S)
    assert np.linalg.norm(mug0.pose.sp.p - base.hanging_pose(0).p) < 0.01
    assert not base.success_condition()          # mug1 is still on the table
    place(mug1, base.hang_pose(1, lowered=place_cups.HANG_GAP))   # upright, top bar on spoke 1
    simulate(base, SETTLE_S)                      # it swings under the spoke, and stays
    assert base.success_condition()
    assert min(m.pose.sp.p[2] for m in (mug0, mug1)) > base.task_pose.p[2] + 0.05
    # The pre-hung mug on spoke 3 stays where it was set, and a mug standing by the tree is not hung.
    assert np.linalg.norm(base.hung_mug.pose.sp.p - base.hanging_pose(place_cups.PRELOADED).p) < 0.01
    tree = base.tree.pose.sp
    place(mug1, sapien.Pose(tree.p + tree.to_transformation_matrix()[:3, 0] * 0.16))
    simulate(base, 0.5)
    assert not base.success_condition()


@pytest.mark.parametrize("variation", [0, 2])
def test_place_cups_waypoints_are_rigid_in_the_mug_and_the_tree(make_env, variation):
    """Each mug is gripped one way in its frame (fingers across the handle's plane, never flipped by
    pi), so every pose at the tree is one pose in the tree's frame."""
    env = make_env(place_cups.PlaceCups)
    scenes = [waypoints_in_anchor_frames(env, seed, variation) for seed in range(10)]
    assert len({len(scene) for scene in scenes}) == 1
    anchors = [wp.anchor for wp in env.unwrapped.expert()]
    assert anchors == sum(([f"mug{k}"] * 3 + ["mug_tree"] * 4 for k in range(variation + 1)), []) + ["mug_tree"]
    for i in range(len(scenes[0])):
        assert_one_mode([scene[i][1] for scene in scenes])


def test_holding_any_stack_cups_cup_blocks_success(make_env):
    """RLBench's NothingGrasped covers all three cups, the base cup too."""
    env = make_env(stack_cups.StackCups)
    env.reset(seed=0)
    cups = env.unwrapped.cups
    assert {id(c) for c in env.unwrapped.graspable()} == {id(cups[k]) for k in ("cup1", "cup2", "cup3")}
