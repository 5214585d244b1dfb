"""docs/EXTENDING.md's worked examples are real: run their code, check the new variations and generate demos of them.

The three examples extend tasks of different shapes: open_drawer (a new axis, named in the instruction),
turn_tap (a new axis; the side is an axis no template names) and stack_blocks (a new value appended to
a product of two axes, the 60 existing indices unchanged).
"""

import re
from pathlib import Path

import numpy as np
import pytest
import sapien
from conftest import flat_state

import task_defs
from demo_gen.episode_runner import run_demo
from demo_gen.recorder import TrajectoryRecorder
from polarnet_ms.sim.builders import entities

DOC = Path(__file__).resolve().parents[1] / "docs" / "EXTENDING.md"
NEW = ("open_drawer_tinted", "turn_tap_tinted", "stack_blocks_pink")


@pytest.fixture(scope="module")
def documented():
    """The classes the doc's code blocks define, run in order in one namespace."""
    namespace = {}
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 3
    exec(compile("\n".join(blocks), str(DOC), "exec"), namespace)  # noqa: S102 - our own documentation
    return {name: task_defs.task_class(name) for name in NEW}


@pytest.fixture(scope="module")
def envs(documented):
    made = {}
    yield lambda name: made.setdefault(name, task_defs.make(name))
    for env in made.values():
        env.close()


def _rgb(link) -> tuple:
    body = entities(link)[0].find_component_by_type(sapien.render.RenderBodyComponent)
    return tuple(round(float(c), 3) for c in body.render_shapes[0].parts[0].material.base_color[:3])


def test_documented_variations_and_instructions(documented):
    drawer, tap, blocks = (documented[name] for name in NEW)
    assert (drawer.task_name, drawer.env_id) == ("open_drawer_tinted", "OpenDrawerTinted-v1")
    assert tap.env_id == "TurnTapTinted-v1" and blocks.env_id == "StackBlocksPink-v1"
    for name in NEW:
        assert task_defs.task_class(name) is documented[name] and name not in task_defs.TASKS
    assert (drawer.variation_count, tap.variation_count, blocks.variation_count) == (6, 4, 63)
    assert drawer.instructions(0) == ["open the blue bottom drawer"]
    assert drawer.instructions(5) == ["open the yellow top drawer"]
    assert [tap.instructions(v)[0] for v in range(4)] == ["turn the red tap", "turn the blue tap"] * 2
    assert [tap.variations.values(v).side for v in range(4)] == ["left", "left", "right", "right"]
    stack = task_defs.task_class("stack_blocks")
    assert [blocks.instructions(v) for v in range(60)] == [stack.instructions(v) for v in range(60)]
    assert [blocks.instructions(v)[0] for v in (60, 61, 62)] == ["stack 2 pink blocks", "stack 3 pink blocks",
                                                                "stack 4 pink blocks"]


def test_appended_variations_keep_the_existing_episodes(envs):
    """stack_blocks_pink's variation 7 is stack_blocks' variation 7: same seed, same scene."""
    for name in ("stack_blocks", "stack_blocks_pink"):
        envs(name).reset(seed=3, options={"variation": 7})
    np.testing.assert_array_equal(flat_state(envs("stack_blocks")), flat_state(envs("stack_blocks_pink")))


def test_documented_resets_read_the_values(envs):
    env = envs("turn_tap_tinted")
    env.reset(seed=4, options={"variation": 3})   # right handle, blue (TurnTap's old TURN[3] overflowed)
    base = env.unwrapped
    assert base.side == 1 and base.values.side == "right"
    assert [_rgb(h) for h in base.tap.handles] == [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
    state = flat_state(env)
    env.reset(seed=4, options={"variation": 3})
    np.testing.assert_array_equal(state, flat_state(env))
    env = envs("stack_blocks_pink")
    env.reset(seed=4, options={"variation": 61})
    base = env.unwrapped
    assert base.count == 3 and {_rgb(b) for b in base.targets} == {(1.0, 0.6, 0.8)}
    assert {_rgb(b) for b in base.distractors} != {(1.0, 0.6, 0.8)}


@pytest.mark.parametrize(("task", "variation", "seeds"), [("open_drawer_tinted", 5, (0, 1)),
                                                          ("turn_tap_tinted", 3, (0, 1)),
                                                          ("stack_blocks_pink", 60, (0, 1))])
def test_documented_variations_give_demos(envs, task, variation, seeds):
    """The inherited experts succeed on the new variations (a couple of demos each, as demo_gen records them)."""
    recorder = TrajectoryRecorder(envs(task))
    results = [run_demo(recorder, task, seed, variation) for seed in seeds]
    assert all(r.success for r in results), [r.reason for r in results]
    assert {r.variation for r in results} == {variation}
    assert all(r.record.episode.instructions == task_defs.instructions(task, variation) for r in results)
