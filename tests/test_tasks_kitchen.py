"""put_item_in_drawer, turn_tap, close_jar, meat_off_grill: determinism, success semantics,
instructions verbatim (spec §2.4-§2.7) and expert success."""

import gymnasium as gym
import numpy as np
import pytest
from conftest import flat_state

import task_defs.close_jar
import task_defs.meat_off_grill
import task_defs.put_item_in_drawer
import task_defs.turn_tap
from demo_gen.episode_runner import run_demo
from demo_gen.recorder import TrajectoryRecorder

CLASSES = {cls.task_name: cls for cls in (task_defs.put_item_in_drawer.PutItemInDrawer, task_defs.turn_tap.TurnTap,
                                          task_defs.close_jar.CloseJar, task_defs.meat_off_grill.MeatOffGrill)}
TASKS = tuple(CLASSES)

# spec §1.5, index order
COLOUR_NAMES = ["red", "maroon", "lime", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray",
                "orange", "olive", "purple", "teal", "azure", "violet", "rose", "black", "white"]
# spec §2.4-§2.7: (options in variation order, description templates)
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


@pytest.fixture(scope="module")
def env_for():
    cache = {}

    def get(task):
        if task not in cache:
            cache[task] = TrajectoryRecorder(gym.make(CLASSES[task].env_id, obs_mode="state", sim_backend="physx_cpu"))
        return cache[task]

    yield get
    for env in cache.values():
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_instructions_verbatim_for_every_variation(task):
    options, templates = SPEC[task]
    cls = CLASSES[task]
    assert cls.variation_count == len(options)
    assert cls.task_name == task
    for variation, option in enumerate(options):
        assert cls.instructions(variation) == [t.replace("%s", option) for t in templates]


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_same_initial_state(env_for, task):
    env = env_for(task)
    env.reset(seed=11, options={"variation": 1})
    first = flat_state(env)
    env.reset(seed=12, options={"variation": 1})
    other = flat_state(env)
    env.reset(seed=11, options={"variation": 1})
    np.testing.assert_array_equal(first, flat_state(env))
    assert np.abs(first - other).max() > 1e-3


@pytest.mark.parametrize("task", TASKS)
def test_success_false_at_reset_and_when_idle(env_for, task):
    env = env_for(task)
    for seed in range(2):
        _, info = env.reset(seed=seed)
        assert not bool(info["success"][0])
        hold = env.unwrapped.agent.robot.get_qpos()[0, :7].numpy()
        for _ in range(20):
            _, _, _, _, info = env.step(np.concatenate([hold, [1.0]]).astype(np.float32))
        assert not bool(info["success"][0])


def expert_rate(env, task, seeds):
    results = [run_demo(env, task, seed, None) for seed in seeds]
    return sum(r.success for r in results) / len(results), {r.seed: r.reason for r in results if not r.success}


@pytest.mark.parametrize("task", TASKS)
def test_expert_success_over_10_seeds(env_for, task):
    rate, failures = expert_rate(env_for(task), task, range(1000, 1010))
    assert rate >= 0.9, failures


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_expert_success_over_100_seeds(env_for, task):
    rate, failures = expert_rate(env_for(task), task, range(2000, 2100))
    assert rate >= 0.9, failures
