"""The task environments: gymnasium API, determinism, success semantics, instructions, capture."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import SIM_TASKS, assert_rigid_in_anchor_frames, flat_state

import task_defs


@pytest.mark.parametrize("task", SIM_TASKS)
def test_gymnasium_env_checker(task):
    from gymnasium.utils.env_checker import check_env
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    env = CPUGymWrapper(task_defs.task_class(task)(obs_mode="state", sim_backend="physx_cpu"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("task", SIM_TASKS)
def test_same_seed_same_initial_state(make_env, task):
    env = make_env(task)
    env.reset(seed=11, options={"variation": 1})
    first = flat_state(env)
    env.reset(seed=12, options={"variation": 1})
    other = flat_state(env)
    env.reset(seed=11, options={"variation": 1})
    again = flat_state(env)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 1e-3


@pytest.mark.parametrize("task", SIM_TASKS)
def test_given_variation_matches_drawn_variation(make_env, task):
    """A drawn variation and the same variation given explicitly give the same scene (replayability)."""
    env = make_env(task)
    env.reset(seed=5)
    drawn, state = env.unwrapped.variation, flat_state(env)
    env.reset(seed=5, options={"variation": drawn})
    np.testing.assert_array_equal(state, flat_state(env))


@pytest.mark.parametrize("task", SIM_TASKS)
def test_success_false_at_reset_and_when_idle(make_env, task):
    env = make_env(task)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert not bool(info["success"][0])
        hold = env.unwrapped.agent.robot.get_qpos()[0, :7].numpy()
        for _ in range(20):
            _, _, _, _, info = env.step(np.concatenate([hold, [1.0]]).astype(np.float32))
        assert not bool(info["success"][0])


def test_variation_out_of_range_is_a_clear_error(make_env):
    from polarnet_ms.sim.base_env import VariationError

    with pytest.raises(VariationError, match="out of range 0..2"):
        make_env("open_drawer").reset(seed=0, options={"variation": 3})


def test_registry():
    assert task_defs.TASKS["open_drawer"] == "OpenDrawer-v1" and task_defs.TASKS["push_buttons"] == "PushButtons-v1"
    assert task_defs.variation_count("open_drawer") == 3
    assert task_defs.variation_count("push_buttons") == 50
    for name in task_defs.TASKS:
        cls = task_defs.task_class(name)
        assert cls.task_name == name and task_defs.env_id(name, importable=True) == f"task_defs:{cls.env_id}"
        for v in range(cls.variation_count):
            assert task_defs.instructions(name, v) and all(isinstance(s, str) and s for s in cls.instructions(v))
    with pytest.raises(task_defs.UnknownTaskError, match="available: .*open_drawer"):
        task_defs.variation_count("open_jar")
    with pytest.raises(ValueError):
        task_defs.instructions("open_drawer", 3)


def test_instructions_of_every_variation_are_main_s():
    """Each task's declared variations give, index for index, the instructions the hand-written decoders
    gave (tests/data/instructions.json, written from them once): the same 249 variations in the same order."""
    expected = json.loads((Path(__file__).parent / "data" / "instructions.json").read_text())
    assert sorted(expected) == sorted(task_defs.TASKS)
    assert sum(len(per) for per in expected.values()) == sum(map(task_defs.variation_count, task_defs.TASKS)) == 249
    for name, per_variation in expected.items():
        assert task_defs.variation_count(name) == len(per_variation), name
        for v, instructions in enumerate(per_variation):
            assert task_defs.instructions(name, v) == instructions, (name, v)


def test_every_task_declares_its_variations():
    from polarnet_ms.sim.variations import Values

    for name in task_defs.TASKS:
        cls = task_defs.task_class(name)
        assert "instructions" not in vars(cls), f"{name}: instructions come from its declared variations"
        assert len(cls.variations) == cls.variation_count
        axes = cls.variations.axes
        for v in range(cls.variation_count):
            values = cls.variations.values(v)
            assert isinstance(values, Values) and tuple(values) == axes
    stack = task_defs.task_class("stack_blocks").variations
    assert (stack.values(59).colour.name, stack.values(59).count) == ("white", 4)
    assert stack.index(colour=stack.values(7).colour, count=3) == 7
    jar = task_defs.task_class("close_jar").variations.values(3)
    assert (jar.colour.name, jar.jar) == ("green", 1)
    buttons = task_defs.task_class("push_buttons").variations.values(5).buttons
    assert [c.name for c in buttons] == ["maroon", "green", "navy"]
    assert [task_defs.task_class("place_cups").variations.values(v).count for v in range(3)] == [1, 2, 3]


def test_variations_product_listed_and_joined():
    from polarnet_ms.sim.colors import COLORS
    from polarnet_ms.sim.variations import VariationError, Variations

    grid = Variations.product(["{count} {colour} blocks"], colour=COLORS[:2], count=(2, 3, 4))
    assert len(grid) == 6 and grid.axes == ("colour", "count")
    assert [grid.instructions(v)[0] for v in (0, 2, 3)] == ["2 red blocks", "4 red blocks", "2 maroon blocks"]
    assert grid.values(4)["count"] == 3 and grid.values(4).colour.rgb == COLORS[1].rgb
    more = grid + Variations.listed([lambda v: f"just {v.count} {v.colour}"], ["count", "colour"], [(5, COLORS[2])])
    assert len(more) == 7 and more.instructions(6) == ["just 5 lime"] and more.instructions(3) == grid.instructions(3)
    for bad in (-1, 7, True):
        with pytest.raises(VariationError, match="out of range 0..6"):
            more.values(bad)
    with pytest.raises(ValueError, match="axes"):
        grid + Variations.product(["{drawer}"], drawer=("top",))
    with pytest.raises(ValueError, match="has 1 values"):
        Variations.listed(["{a}{b}"], ["a", "b"], [(1,)])
    with pytest.raises(AttributeError, match="read-only"):
        grid.values(0).count = 5
    with pytest.raises(AttributeError, match="no variation value 'drawer'"):
        grid.values(0).drawer


def test_open_drawer_instructions_verbatim():
    assert task_defs.instructions("open_drawer", 1) == [
        "open the middle drawer", "grip the middle handle and pull the middle drawer open",
        "slide the middle drawer open"]
    assert [task_defs.instructions("open_drawer", v)[0] for v in range(3)] == [
        "open the bottom drawer", "open the middle drawer", "open the top drawer"]


def test_push_buttons_variations_follow_rlbench_order():
    first = [task_defs.instructions("push_buttons", v)[0] for v in range(50)]
    assert first[0] == "push the maroon button"
    assert first[2] == "push the maroon button, then push the green button, then push the blue button"
    assert first[47] == "push the maroon button, then push the green button, then push the white button"
    assert first[49] == "push the maroon button, then push the blue button"
    assert len(set(first)) == 19  # RLBench's push_buttons: 19 distinct first descriptions
    assert task_defs.instructions("push_buttons", 5) == [
        "push the maroon button, then push the green button, then push the navy button",
        "press the maroon button, then press the green button, then press the navy button",
        "push down the button with the maroon base, then the green one, then the navy one"]
    thirds = [first[v].rsplit(" ", 2)[-2] for v in range(2, 48, 3)]
    assert thirds == ["blue", "navy", "yellow", "cyan", "magenta", "silver", "gray", "orange", "olive",
                      "purple", "teal", "azure", "violet", "rose", "black", "white"]


def test_capture_contract(make_env):
    """Four 128x128 cameras; depth in metres; back-projected points agree with the TCP and table."""
    env = make_env("open_drawer")
    env.reset(seed=0)
    keystep = env.unwrapped.capture(1.0)
    assert sorted(keystep.cameras) == ["front", "left_shoulder", "right_shoulder", "wrist"]
    for frame in keystep.cameras.values():
        assert frame.rgb.shape == (128, 128, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth.shape == (128, 128) and frame.depth.dtype == np.float32
        assert 0.05 < np.median(frame.depth[frame.depth > 0]) < 5.0
    # The front camera sees the table top: many back-projected points lie at z = 0.752.
    xyz = keystep.cameras["front"].xyz.reshape(-1, 3)
    assert np.mean(np.abs(xyz[:, 2] - 0.752) < 0.004) > 0.2
    np.testing.assert_allclose(np.linalg.norm(keystep.tcp_pose[3:]), 1.0, atol=1e-6)
    assert keystep.qpos.shape == (9,)


def test_back_projected_points_match_the_renderer(make_env):
    """CameraFrame.xyz (from depth, intrinsics, cam2world) equals SAPIEN's own position buffer to 1 mm."""
    env = make_env("open_drawer")
    env.reset(seed=0)
    base = env.unwrapped
    keystep = base.capture(1.0)
    for name in ("front", "wrist"):
        sensor = base.scene.sensors[name]
        position = sensor.get_obs(rgb=False, depth=False, position=True, segmentation=False)["position"]
        gl = position[0].numpy().astype(np.float64) / 1000.0  # OpenGL camera frame, stored in mm
        cam2world_gl = sensor.get_params()["cam2world_gl"][0].numpy()
        world = gl @ cam2world_gl[:3, :3].T + cam2world_gl[:3, 3]
        frame = keystep.cameras[name]
        hit = frame.depth > 0
        assert hit.mean() > 0.5
        assert np.abs(world - frame.xyz)[hit].max() < 1.5e-3


def test_several_scenes_per_env_are_refused():
    import gymnasium as gym

    with pytest.raises(ValueError, match="num_envs=1"):
        gym.make(task_defs.env_id("open_drawer"), num_envs=2, obs_mode="state")


def test_push_buttons_press_thresholds(make_env):
    """The cap barely sags under its own weight, a 0.5 mm press is not a press, a 1.5 mm one is."""
    from polarnet_ms.sim.builders import Button

    env = make_env("push_buttons")
    env.reset(seed=3, options={"variation": 0})    # variation 0: one target button
    task = env.unwrapped
    joint = task.buttons[0].articulation.active_joints[0]
    sag = Button.REST - float(task.buttons[0].articulation.get_qpos()[0, 0])
    assert 0.0 <= sag < 1e-4, sag
    settled = float(task.buttons[0].articulation.get_qpos()[0, 0])
    try:
        for depth, pressed in ((0.0005, False), (0.0015, True)):
            joint.set_drive_target(Button.REST - depth)
            for _ in range(200):
                task.scene.step()
            moved = settled - float(task.buttons[0].articulation.get_qpos()[0, 0])
            assert abs(moved - depth) < 2e-4, (depth, moved)
            assert bool(task.evaluate()["success"][0]) is pressed, depth
    finally:
        joint.set_drive_target(Button.REST)         # the env is shared by the session's other tests


@pytest.mark.parametrize("variation", [0, 2])   # one and three target buttons
def test_push_buttons_waypoints_are_rigid_in_the_buttons_frames(make_env, variation):
    """The hand's yaw is fixed in each button's frame, the frame its visible layout fixes (the square
    base looks the same turned by 90 deg): it no longer follows the robot's wrist."""
    from task_defs.push_buttons import layout_yaw

    assert_rigid_in_anchor_frames(make_env("push_buttons"), variation)
    assert layout_yaw(0.1, (0.0, 0.0), (0.0, 0.0), (0.0, 1.0)) == pytest.approx(0.1 + np.pi / 2)
    assert layout_yaw(3.0, (0.0, 0.0), (0.0, 0.0), (1.0, 0.0)) == pytest.approx(3.0 - np.pi)


@pytest.mark.parametrize("task", ["push_buttons", "sweep_to_dustpan_of_size"])
def test_whole_task_placement_keeps_the_rotated_footprint_in_the_workspace(make_env, task):
    """RLBench's SpawnBoundary: the yaw is re-drawn until the rotated footprint fits the workspace."""
    from polarnet_ms.sim import base_env

    env = make_env(task).unwrapped
    (x0, x1), (y0, y1) = env.task_bounds
    corners = np.array([[x, y, 0.0] for x in (x0, x1) for y in (y0, y1)])
    yaws = []
    for seed in range(300):
        pose, fits = env._sample_task_pose(np.random.default_rng(seed))
        world = corners @ pose.to_transformation_matrix()[:3, :3].T + pose.p
        assert fits
        for axis, (lo, hi) in enumerate((base_env.WORKSPACE_X, base_env.WORKSPACE_Y)):
            assert world[:, axis].min() >= lo - 1e-9 and world[:, axis].max() <= hi + 1e-9
        yaws.append(2 * np.arctan2(pose.q[3], pose.q[0]))
    assert np.ptp(np.cos(yaws)) > 1.0              # both orientations that fit occur (about yaw 0 and pi)


def test_a_footprint_wider_than_the_workspace_fails_the_placement(make_env, monkeypatch):
    env = make_env("open_drawer").unwrapped
    monkeypatch.setattr(env, "task_bounds", ((-1.0, 1.0), (-1.0, 1.0)))
    assert env._sample_task_pose(np.random.default_rng(0))[1] is False
