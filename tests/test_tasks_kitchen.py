"""put_item_in_drawer, turn_tap, close_jar, meat_off_grill: instructions verbatim (RLBench's task files), and
the experts' waypoints rigid in the frames of the objects they act on.

Determinism, idle success and expert success of every registered task: test_envs.py, test_experts.py."""

import numpy as np
import pytest
from conftest import assert_rigid_in_anchor_frames

import task_defs.close_jar
import task_defs.meat_off_grill
import task_defs.put_item_in_drawer
import task_defs.turn_tap

CLASSES = {cls.task_name: cls for cls in (task_defs.put_item_in_drawer.PutItemInDrawer, task_defs.turn_tap.TurnTap,
                                          task_defs.close_jar.CloseJar, task_defs.meat_off_grill.MeatOffGrill)}
TASKS = tuple(CLASSES)

# RLBench's colour list (rlbench/const.py), index order
COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]
# RLBench's task files: (options in variation order, description templates)
SPEC = {
    "put_item_in_drawer": (["bottom", "middle", "top"],
                           ["put the item in the %s drawer", "put the block away in the %s drawer",
                            "open the %s drawer and place the block inside of it", "leave the block in the %s drawer"]),
    "turn_tap": (["left", "right"], ["turn %s tap", "rotate the %s tap", "grasp the %s tap and turn it"]),
    "close_jar": (COLOUR_NAMES,
                  ["close the %s jar", "screw on the %s jar lid",
                   "grasping the lid, lift it from the table and use it to seal the %s jar",
                   "pick up the lid from the table and put it on the %s jar"]),
    "meat_off_grill": (["chicken", "steak"],
                       ["take the %s off the grill", "pick up the %s and place it next to the grill",
                        "remove the %s from the grill and set it down to the side"]),
}


@pytest.mark.parametrize("task", TASKS)
def test_instructions_verbatim_for_every_variation(task):
    options, templates = SPEC[task]
    cls = CLASSES[task]
    assert cls.variation_count == len(options)
    assert cls.task_name == task
    for variation, option in enumerate(options):
        assert cls.instructions(variation) == [t.replace("%s", option) for t in templates]




# ----- waypoints rigid in their objects' frames ---------------------------------------------------
@pytest.mark.parametrize("variation", [0, 1])
def test_turn_tap_waypoints_are_rigid_in_the_tap_frame(make_env, variation):
    """The grasp never flips by pi with the tap's yaw (it did in 22 of 40 seeds with wrist centring)."""
    assert_rigid_in_anchor_frames(make_env("turn_tap"), variation)


@pytest.mark.parametrize("variation", [0, 1])
def test_meat_off_grill_waypoints_are_rigid_in_the_meat_and_grill_frames(make_env, variation):
    """Grasp in the meat's frame, release in the grill's; the meat rests level (it used to roll 5-15 deg)."""
    env = make_env("meat_off_grill")
    assert_rigid_in_anchor_frames(env, variation)
    meat = env.unwrapped.meats[variation].pose.sp
    assert meat.to_transformation_matrix()[2, 2] > np.cos(np.deg2rad(0.5))


def test_the_meats_mesh_lies_on_a_horizontal_face():
    import trimesh

    from polarnet_ms.sim.kitchen import SPHERE_FACE_DEPTH, unit_sphere_file

    mesh = trimesh.load(unit_sphere_file(), force="mesh")
    bottom = mesh.vertices[:, 2] < mesh.vertices[:, 2].min() + 1e-6
    assert bottom.sum() == 3 and abs(mesh.vertices[:, 2].min() + SPHERE_FACE_DEPTH) < 1e-5
    assert abs(mesh.vertices[:, 2].max() - SPHERE_FACE_DEPTH) < 1e-5


@pytest.mark.parametrize("variation", [0, 1])   # the target is jar0, jar1
def test_close_jar_waypoints_are_rigid_in_the_lid_and_jar_frames(make_env, variation):
    """The round lid's and target jar's frames point from the lid to the jar; the hand is fixed in them."""
    env = make_env("close_jar")
    assert_rigid_in_anchor_frames(env, variation)
    base = env.unwrapped
    lid, jar = base.lid.pose.sp, base.target.pose.sp
    towards = (jar.p - lid.p)[:2] / np.linalg.norm((jar.p - lid.p)[:2])
    for frame in (lid, jar):
        assert np.dot(frame.to_transformation_matrix()[:2, 0], towards) > np.cos(np.deg2rad(2))
