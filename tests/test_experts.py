"""Scripted experts succeed on most seeds (measured over many seeds, not asserted for one)."""

import pytest
from conftest import EXPERT_TASKS

from demo_gen.episode_runner import run_demo


def success_rate(env, task, seeds):
    results = [run_demo(env, task, seed, None) for seed in seeds]
    failures = {r.seed: r.reason for r in results if not r.success}
    return sum(r.success for r in results) / len(results), failures


@pytest.mark.parametrize("task", EXPERT_TASKS)
def test_expert_success_over_20_seeds(make_env, task):
    rate, failures = success_rate(make_env(task), task, range(1000, 1020))
    assert rate >= 0.95, failures


@pytest.mark.slow
@pytest.mark.parametrize("task", EXPERT_TASKS)
def test_expert_success_over_100_seeds(make_env, task):
    rate, failures = success_rate(make_env(task), task, range(2000, 2100))
    assert rate >= 0.95, failures
