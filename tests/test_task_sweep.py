"""sweep_to_dustpan_of_size: success semantics and instructions against RLBench's task files. Determinism, idle
success and expert success: test_envs.py, test_experts.py.
"""

import gymnasium as gym
import pytest
import sapien
from conftest import assert_rigid_in_anchor_frames

import task_defs.sweep_to_dustpan_of_size as sweep
from demo_gen.recorder import TrajectoryRecorder

TASK = "sweep_to_dustpan_of_size"


@pytest.fixture(scope="module")
def env():
    env = TrajectoryRecorder(gym.make(sweep.SweepToDustpanOfSize.env_id, obs_mode="state", sim_backend="physx_cpu"))
    yield env
    env.close()


def test_instructions_verbatim():
    cls = sweep.SweepToDustpanOfSize
    assert cls.variation_count == 2
    for v, size in enumerate(["tall", "short"]):
        assert cls.instructions(v) == [
            f"sweep dirt to the {size} dustpan",
            f"sweep the dirt up into the {size} dustpan",
            f"use the broom to brush the dirt into the {size} dustpan",
            f"clean up the dirt with the {size} pan"]


def test_success_needs_all_dirt_in_the_chosen_dustpan(env):
    """Both sensor boxes at the spec's places; all five pieces, in the named one, count."""
    for variation, (inside, outside) in enumerate([((0.0, -0.275), (0.041, 0.187)), ((0.041, 0.187), (0.0, -0.275))]):
        env.reset(seed=3, options={"variation": variation})
        base = env.unwrapped

        def put(dirt, xy):
            dirt.set_pose(base.task_pose * sapien.Pose(p=[xy[0], xy[1], sweep.FLOOR + sweep.DIRT_EDGE / 2]))

        for k, dirt in enumerate(base.dirt):
            put(dirt, (inside[0] + 0.012 * (k - 2), inside[1]))
        assert base.success_condition(), variation
        put(base.dirt[0], outside)
        assert not base.success_condition(), variation


def test_waypoints_are_fixed_in_the_broom_and_the_dustpan_frames(env):
    """The grasp is one pose in the broom's frame and the sweep one path in the chosen dustpan's,
    in placements near yaw 0 and near pi alike (seeds 0-5 have both): one mode per variation."""
    for variation in range(2):
        assert_rigid_in_anchor_frames(env, variation, seeds=range(6))
        anchors = {wp.anchor for wp in env.unwrapped.expert()}
        assert anchors == {"broom", f"dustpan_{sweep.DUSTPANS[variation].name}"}
