"""Scripted experts succeed on most seeds (measured over many seeds, not asserted for one)."""

import pytest
from conftest import SIM_TASKS

from demo_gen.episode_runner import run_demo

FOUNDATION = ("open_drawer", "push_buttons")  # measured over 20 seeds in CI, the others over 10
EXPERT_BAR = {"open_drawer": 0.95, "push_buttons": 0.95}  # the others: 90 %


def successes(env, task, seeds):
    results = [run_demo(env, task, seed, None) for seed in seeds]
    return sum(r.success for r in results), {r.seed: r.reason for r in results if not r.success}


@pytest.mark.parametrize("task", SIM_TASKS)
def test_expert_success_in_ci(make_env, task):
    n = 20 if task in FOUNDATION else 10
    wins, failures = successes(make_env(task), task, range(1000, 1000 + n))
    assert wins >= round(n * EXPERT_BAR.get(task, 0.9)), failures


@pytest.mark.slow
@pytest.mark.parametrize("task", SIM_TASKS)
def test_expert_success_over_100_seeds(make_env, task):
    wins, failures = successes(make_env(task), task, range(2000, 2100))
    assert wins >= 100 * EXPERT_BAR.get(task, 0.9), failures
