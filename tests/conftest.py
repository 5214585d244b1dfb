import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
warnings.filterwarnings("ignore", category=UserWarning)

import task_defs  # noqa: E402

SIM_TASKS = tuple(sorted(task_defs.TASKS))      # every registered task: API, determinism, idle success
EXPERT_TASKS = ("open_drawer", "push_buttons")  # measured here; the other tasks' tests measure their own


@pytest.fixture(scope="session")
def make_env():
    """Build each task's env once per test session (the first render costs seconds)."""
    import gymnasium as gym

    import task_defs
    from demo_gen.recorder import TrajectoryRecorder

    cache = {}

    def get(task: str):
        if task not in cache:
            env = gym.make(task_defs.env_id(task), obs_mode="state", sim_backend="physx_cpu")
            cache[task] = TrajectoryRecorder(env)
        return cache[task]

    yield get
    for env in cache.values():
        env.close()


def run_module(module: str, *args, timeout=900):
    """Run ``python -m module args`` as a user would; returns the CompletedProcess."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """3 real demos each of open_drawer and push_buttons, made once per session with 2 workers."""
    out = tmp_path_factory.mktemp("demos")
    run = run_module("demo_gen", "--task", "open_drawer,push_buttons", "--episodes", 3, "--out", out, "--workers", 2)
    assert run.returncode == 0, run.stderr
    return out


def flat_state(env) -> np.ndarray:
    def leaves(tree):
        if isinstance(tree, dict):
            return [x for k in sorted(tree) for x in leaves(tree[k])]
        return [np.asarray(tree).ravel()]

    return np.concatenate(leaves(env.unwrapped.get_state_dict()))


def waypoints_in_anchor_frames(env, seed: int, variation: int) -> list:
    """[(name, pose in its anchor's frame)] of the expert's waypoints for the scene at reset, in order."""
    env.reset(seed=seed, options={"variation": variation})
    base = env.unwrapped
    out = []
    for wp in base.expert():
        anchor = base.scene.actors.get(wp.anchor) or base.scene.articulations.get(wp.anchor)
        assert anchor is not None, f"{wp.name}: anchor {wp.anchor!r} is not a scene entity"
        out.append((wp.name, anchor.pose.sp.inv() * wp.pose))
    return out


def assert_one_mode(poses, degrees: float = 3.0, metres: float = 0.003) -> None:
    """All ``poses`` (one waypoint over many scenes, each in its anchor's frame) within ``degrees`` and
    ``metres`` of the first: the target is rigid in the object's frame, it never flips to another grasp."""
    first = poses[0]
    for pose in poses[1:]:
        turn = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(first.q, pose.q))))))
        assert turn < degrees and np.linalg.norm(pose.p - first.p) < metres, (first, pose)


def assert_rigid_in_anchor_frames(env, variation: int, seeds=range(10), names=None) -> None:
    """Every waypoint (or those ``names``) of the expert is rigid in its anchor's frame over ``seeds``."""
    scenes = [waypoints_in_anchor_frames(env, seed, variation) for seed in seeds]
    assert len({len(scene) for scene in scenes}) == 1, [len(scene) for scene in scenes]
    for i, (name, _) in enumerate(scenes[0]):
        if names is None or name in names:
            assert_one_mode([scene[i][1] for scene in scenes])
