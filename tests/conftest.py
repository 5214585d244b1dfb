import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
warnings.filterwarnings("ignore", category=UserWarning)

SIM_TASKS = ("open_drawer", "push_buttons")


@pytest.fixture(scope="session")
def make_env():
    """Build each task's env once per test session (the first render costs seconds)."""
    import gymnasium as gym

    import task_defs
    from demo_gen.recorder import TrajectoryRecorder

    cache = {}

    def get(task: str):
        if task not in cache:
            cache[task] = TrajectoryRecorder(gym.make(task_defs.env_id(task), obs_mode="state", sim_backend="physx_cpu"))
        return cache[task]

    yield get
    for env in cache.values():
        env.close()


def flat_state(env) -> np.ndarray:
    def leaves(tree):
        if isinstance(tree, dict):
            return [x for k in sorted(tree) for x in leaves(tree[k])]
        return [np.asarray(tree).ravel()]

    return np.concatenate(leaves(env.unwrapped.get_state_dict()))
