"""python -m demo_gen end to end: datasets, replay with ManiSkill's tool, resume, bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_module

import task_defs
from polarnet_ms.data.dataset import DemoDataset


def demo_gen(*args):
    return run_module("demo_gen", *args)


def test_dataset_contents(small_dataset):
    for task in ("open_drawer", "push_buttons"):
        ds = DemoDataset(small_dataset / task)
        assert len(ds) == 3 and ds.keeps_table_points is False  # the task's table rule, recorded
        summary = json.loads((small_dataset / task / "summary.json").read_text())
        assert summary["kept"] == 3 and summary["attempts"] >= 3
        assert summary["provenance"]["versions"]["mani-skill"] == "3.0.1"
        for i in range(len(ds)):
            ep = ds[i]
            assert ep.instructions == task_defs.instructions(task, ep.variation)
            assert len(ep.keysteps) >= 3 and ep.keysteps[0].frame == 0
            assert ep.keysteps[0].gripper_open == 1.0
            assert ep.actions().shape == (len(ep.keysteps) - 1, 9)
            for cam in ("left_shoulder", "right_shoulder", "wrist", "front"):
                assert ep.keysteps[-1].cameras[cam].rgb.std() > 5  # a real image, not blank
            meta = ds.meta[i]
            assert meta["info"]["keystep_check"]["matched"] == meta["info"]["keystep_check"]["waypoints"]


def test_open_drawer_keysteps_follow_the_waypoints(small_dataset):
    ds = DemoDataset(small_dataset / "open_drawer")
    for i in range(len(ds)):
        ep = ds[i]
        assert len(ep.keysteps) == 4  # start + pre-grasp, grasp (gripper closes), pull
        assert [k.gripper_open for k in ep.keysteps] == [1.0, 1.0, 0.0, 0.0]


@pytest.mark.parametrize("task", ["open_drawer", "push_buttons"])
def test_demos_replay_to_success_with_maniskill_replay_tool(small_dataset, task):
    run = subprocess.run([sys.executable, "-m", "mani_skill.trajectory.replay_trajectory",
                          "--traj-path", str(small_dataset / task / "trajectory.h5")],
                         capture_output=True, text=True, timeout=300, cwd=small_dataset)
    assert "3/3=100.00% demos saved" in run.stdout + run.stderr, run.stdout[-2000:] + run.stderr[-2000:]


def test_resume_extends_without_redoing(small_dataset, tmp_path):
    out = tmp_path / "demos"
    assert demo_gen("--task", "push_buttons", "--episodes", 2, "--out", out, "--workers", 1).returncode == 0
    first = [DemoDataset(out / "push_buttons")[i].seed for i in range(2)]
    log = (out / "push_buttons" / "parts" / "attempts.jsonl").read_text().splitlines()
    run = demo_gen("--task", "push_buttons", "--episodes", 3, "--out", out, "--workers", 1)
    assert run.returncode == 0, run.stderr
    ds = DemoDataset(out / "push_buttons")
    seeds = [ds[i].seed for i in range(len(ds))]
    assert seeds[:2] == first and len(seeds) == 3
    assert (out / "push_buttons" / "parts" / "attempts.jsonl").read_text().splitlines()[: len(log)] == log
    # the same seeds as a 2-worker run over the same range: the dataset does not depend on workers
    reference = [DemoDataset(small_dataset / "push_buttons")[i].seed for i in range(3)]
    assert seeds == reference
    reread = DemoDataset(small_dataset / "push_buttons")
    np.testing.assert_array_equal(ds[2].keysteps[-1].tcp_pose, reread[2].keysteps[-1].tcp_pose)
    again = demo_gen("--task", "push_buttons", "--episodes", 3, "--out", out, "--workers", 1)
    assert "kept 3/3" in again.stdout


@pytest.mark.parametrize("args, message", [
    (["--task", "open_jar"], "unknown task 'open_jar'"),
    (["--task", "open_drawer", "--variation", "3"], "--variation 3 out of range for open_drawer (0..2)"),
    (["--task", "open_drawer", "--variation", "x"], "give an index or 'all'"),
    (["--task", "open_drawer", "--episodes", "0"], "must be >= 1"),
    (["--task", "open_drawer", "--out", "/proc/polarnet"], "cannot write to /proc/polarnet/open_drawer"),
])
def test_bad_input_is_a_one_line_error(args, message):
    run = demo_gen(*args)
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "Traceback" not in run.stderr
    assert message in run.stderr


def test_mismatched_existing_dataset_is_refused_not_overwritten(small_dataset):
    before = (small_dataset / "open_drawer" / "trajectory.h5").read_bytes()
    run = demo_gen("--task", "open_drawer", "--episodes", 3, "--out", small_dataset, "--seed-start", 50)
    assert run.returncode == 2 and "--seed-start 0" in run.stderr and "Traceback" not in run.stderr
    assert (small_dataset / "open_drawer" / "trajectory.h5").read_bytes() == before


def test_ray_backend_writes_the_same_demos(small_dataset, tmp_path):
    run = demo_gen("--task", "push_buttons", "--episodes", 2, "--out", tmp_path, "--workers", 2, "--backend", "ray")
    assert run.returncode == 0, run.stderr[-3000:]
    ray_ds, local = DemoDataset(tmp_path / "push_buttons"), DemoDataset(small_dataset / "push_buttons")
    assert [ray_ds[i].seed for i in range(2)] == [local[i].seed for i in range(2)]
    for i in range(2):
        np.testing.assert_array_equal(ray_ds[i].keysteps[-1].qpos, local[i].keysteps[-1].qpos)
