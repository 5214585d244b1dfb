"""The block-moving tasks: slide_block_to_color_target, reach_and_drag, stack_blocks.

Success semantics, scene colours and every variation's instructions against RLBench's task files. Determinism,
idle success and expert success of every registered
task: test_envs.py, test_experts.py.
"""

import gymnasium as gym
import numpy as np
import pytest
import sapien
from conftest import assert_rigid_in_anchor_frames

import task_defs.reach_and_drag as reach_and_drag
import task_defs.slide_block_to_color_target as slide_block
import task_defs.stack_blocks as stack_blocks
from demo_gen.recorder import TrajectoryRecorder
from polarnet_ms.maniskill_structs import entities

TASKS = {"slide_block_to_color_target": slide_block.SlideBlockToColorTarget,
         "reach_and_drag": reach_and_drag.ReachAndDrag,
         "stack_blocks": stack_blocks.StackBlocks}
# RLBench's colour list (rlbench/const.py), variation order
COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]


@pytest.fixture(scope="module")
def make_env():
    cache = {}

    def get(task: str):
        if task not in cache:
            cache[task] = TrajectoryRecorder(gym.make(TASKS[task].env_id, obs_mode="state", sim_backend="physx_cpu"))
        return cache[task]

    yield get
    for env in cache.values():
        env.close()


# ----- slide_block_to_color_target ----------------------------------------------------------------
def test_slide_block_instructions_verbatim():
    cls = slide_block.SlideBlockToColorTarget
    assert cls.variation_count == 4
    assert [cls.instructions(v)[0] for v in range(4)] == [
        "slide the block to green target", "slide the block to blue target", "slide the block to pink target",
        "slide the block to yellow target"]
    for v, colour in enumerate(["green", "blue", "pink", "yellow"]):
        assert cls.instructions(v) == [
            f"slide the block to {colour} target",
            f"slide the block onto the {colour} square",
            f"push the block until it is sitting on top of the {colour} target",
            f"slide the block towards the {colour} plane",
            f"cover the {colour} target with the block by pushing the block in its direction"]


def test_slide_block_success_is_the_target_column(make_env):
    """Any overlap of the block with the chosen target's 10 cm column counts; other targets do not."""
    env = make_env("slide_block_to_color_target")
    env.reset(seed=3, options={"variation": 2})
    base = env.unwrapped
    pink, blue = slide_block.TARGETS[2][2], slide_block.TARGETS[1][2]
    half = slide_block.BLOCK_EDGE / 2
    for xy, expected in [(pink, True), ((pink[0] + 0.05 + half - 0.005, pink[1]), True),
                         ((pink[0] + 0.05 + half + 0.005, pink[1]), False), (blue, False)]:
        base.block.set_pose(base.task_pose * sapien.Pose(p=[xy[0], xy[1], half]))
        assert base.success_condition() == expected, xy


def test_slide_block_path_is_fixed_in_the_target_frame(make_env):
    """Every pose of a variation's path, the first (the hand behind the block) included, is the same
    in the target square's frame whatever the placement: one mode per variation."""
    env = make_env("slide_block_to_color_target")
    for v in range(4):
        assert_rigid_in_anchor_frames(env, v, seeds=range(3))
        assert {wp.anchor for wp in env.unwrapped.expert()} == {env.unwrapped.squares[v].name}


# ----- reach_and_drag ---------------------------------------------------------------------------------
# RLBench's reach_and_drag: variation -> (target, d1, d2, d3)
DISTRACTOR_TABLE = {
    0: ("red", "navy", "yellow", "cyan"), 1: ("maroon", "yellow", "cyan", "magenta"),
    2: ("lime", "cyan", "magenta", "silver"), 3: ("green", "magenta", "silver", "gray"),
    4: ("blue", "silver", "gray", "orange"), 5: ("navy", "gray", "orange", "olive"),
    6: ("yellow", "orange", "olive", "purple"), 7: ("cyan", "olive", "purple", "teal"),
    8: ("magenta", "purple", "teal", "azure"), 9: ("silver", "teal", "azure", "violet"),
    10: ("gray", "azure", "violet", "rose"), 11: ("orange", "violet", "rose", "black"),
    12: ("olive", "rose", "black", "white"), 13: ("purple", "black", "white", "red"),
    14: ("teal", "white", "red", "maroon"), 15: ("azure", "red", "maroon", "lime"),
    16: ("violet", "maroon", "lime", "green"), 17: ("rose", "lime", "green", "blue"),
    18: ("black", "green", "blue", "navy"), 19: ("white", "blue", "navy", "yellow"),
}


def _rgb(actor) -> tuple:
    body = entities(actor)[0].find_component_by_type(sapien.render.RenderBodyComponent)
    return tuple(round(float(c), 3) for c in body.render_shapes[0].parts[0].material.base_color[:3])


def test_reach_and_drag_instructions_verbatim():
    cls = reach_and_drag.ReachAndDrag
    assert cls.variation_count == 20
    for v, (target, *_) in DISTRACTOR_TABLE.items():
        assert cls.instructions(v) == [
            f"use the stick to drag the cube onto the {target} target",
            f"pick up the stick and use it to push or pull the cube onto the {target} target",
            f"drag the block towards the {target} square on the table top",
            f"grasping the stick by one end, pick it up and use the its other end to move the block onto the "
            f"{target} target"]


def test_reach_and_drag_square_colours_follow_the_distractor_table(make_env):
    from polarnet_ms.sim.colors import COLORS

    rgb_of = {name: tuple(round(c, 3) for c in rgb) for name, rgb in COLORS}
    env = make_env("reach_and_drag")
    for v, names in DISTRACTOR_TABLE.items():
        env.reset(seed=v, options={"variation": v})
        assert [_rgb(square) for square in env.unwrapped.squares] == [rgb_of[n] for n in names], v


def test_reach_and_drag_waypoints_are_fixed_in_the_stick_cube_and_target_frames(make_env):
    """The grasp is one pose in the stick's frame and the carry one path in the cube's and the target's,
    near yaw 0 and near pi alike (seeds 0-5 have both): one mode per variation."""
    env = make_env("reach_and_drag")
    for variation, seeds in ((0, range(6)), (7, range(3))):
        assert_rigid_in_anchor_frames(env, variation, seeds=seeds)
        anchors = [wp.anchor for wp in env.unwrapped.expert()]
        assert anchors == ["stick"] * 3 + ["cube"] * 2 + ["target0"]


# ----- stack_blocks -------------------------------------------------------------------------------
def test_stack_blocks_instructions_verbatim():
    cls = stack_blocks.StackBlocks
    assert cls.variation_count == 60
    for v in range(60):
        colour, count = COLOUR_NAMES[v // 3], 2 + v % 3  # RLBench's stack_blocks
        assert cls.instructions(v) == [
            f"stack {count} {colour} blocks",
            f"place {count} of the {colour} cubes on top of each other",
            f"pick up and set down {count} {colour} blocks on top of each other",
            f"build a tall tower out of {count} {colour} cubes",
            f"arrange {count} {colour} blocks in a vertical stack on the table top",
            f"set {count} {colour} cubes on top of each other"]
    assert cls.instructions(0)[0] == "stack 2 red blocks" and cls.instructions(59)[0] == "stack 4 white blocks"


def test_stack_blocks_scene_colours_and_spacing(make_env):
    env = make_env("stack_blocks")
    env.reset(seed=4, options={"variation": 13})  # blue x 3
    base = env.unwrapped
    assert {_rgb(b) for b in base.targets} == {(0.0, 0.0, 1.0)}
    distractor = {_rgb(b) for b in base.distractors}
    assert len(distractor) == 1 and distractor != {(0.0, 0.0, 1.0)}  # one shared non-target colour
    local = np.array([(base.task_pose.inv() * b.pose.sp).p for b in base.targets + base.distractors])
    assert np.all(np.abs(local[:, 0]) <= 0.30) and np.all(np.abs(local[:, 1]) <= 0.405)
    assert np.all(np.max(np.abs(local[:, :2]), axis=1) > 0.04)  # none on the platform


def test_stack_blocks_success_counts_target_blocks_in_the_column(make_env):
    env = make_env("stack_blocks")
    env.reset(seed=5, options={"variation": 1})  # red x 3
    base = env.unwrapped

    def stack(blocks):
        for level, block in enumerate(blocks):
            block.set_pose(base.task_pose * sapien.Pose(p=[0.0, 0.0, 0.075 + 0.05 * level]))

    stack(base.targets[:2] + base.distractors[:1])
    assert not base.success_condition()   # only 2 of the 3 needed are target-coloured
    stack(base.targets[1:4])
    assert base.success_condition()


def test_stack_blocks_grasp_is_fixed_by_the_direction_to_the_platform(make_env):
    """Each grasp is anchored on its block, closes on a pair of its faces, and has the TCP's x axis
    within 45 deg of the direction from the block to the platform: one mode in the layout (never
    chosen by the world's or the robot's frame)."""
    env = make_env("stack_blocks")
    for seed in range(10):
        env.reset(seed=seed, options={"variation": 3 * seed + 2})  # 4 blocks each
        base = env.unwrapped
        grasps = [wp for wp in base.expert() if wp.name == "grasp"]
        assert [wp.anchor for wp in grasps] == [block.name for block in base.targets]
        for wp, block in zip(grasps, base.targets):
            hand = wp.pose.to_transformation_matrix()[:3, :3]
            in_block = (block.pose.sp.inv() * wp.pose).to_transformation_matrix()[:3, :3]
            assert hand[2, 2] < -0.999                               # pointing down
            assert np.max(np.abs(in_block[:2, 1])) > 0.999           # fingers close along a face normal
            to_platform = base.platform.pose.sp.p[:2] - block.pose.sp.p[:2]
            cos = hand[:2, 0] @ to_platform / np.linalg.norm(to_platform)
            assert cos >= np.cos(np.pi / 4) - 1e-3, (seed, block.name)
