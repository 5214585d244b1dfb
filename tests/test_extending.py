"""docs/EXTENDING.md's worked example is real: run its code and check the new variations work."""

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import flat_state

import task_defs
from demo_gen.episode_runner import run_demo

DOC = Path(__file__).resolve().parents[1] / "docs" / "EXTENDING.md"


@pytest.fixture(scope="module")
def tinted():
    namespace = {}
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    exec(compile(code, str(DOC), "exec"), namespace)  # noqa: S102 - our own documentation
    env = gym.make("OpenDrawerTinted-v1", obs_mode="state", sim_backend="physx_cpu")
    yield namespace["OpenDrawerTinted"], env
    env.close()


def test_documented_variations_and_instructions(tinted):
    cls, _ = tinted
    assert (cls.task_name, cls.env_id) == ("open_drawer_tinted", "OpenDrawerTinted-v1")
    assert task_defs.task_class("open_drawer_tinted") is cls and "open_drawer_tinted" not in task_defs.TASKS
    assert cls.variation_count == 6
    assert cls.instructions(0) == ["open the blue bottom drawer"]
    assert cls.instructions(5) == ["open the yellow top drawer"]


def test_documented_task_is_deterministic_and_its_expert_succeeds(tinted):
    from demo_gen.recorder import TrajectoryRecorder

    _, env = tinted
    env.reset(seed=4, options={"variation": 5})
    state = flat_state(env)
    env.reset(seed=4, options={"variation": 5})
    np.testing.assert_array_equal(state, flat_state(env))
    recorder = TrajectoryRecorder(env)
    results = [run_demo(recorder, "open_drawer_tinted", seed, None) for seed in range(6)]
    assert sum(r.success for r in results) >= 5, [r.reason for r in results]
    assert {r.variation for r in results} - {0, 1, 2, 3, 4, 5} == set()
