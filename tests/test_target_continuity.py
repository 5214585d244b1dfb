"""The experts' targets are rigid in the frames of the objects they act on (scripts/target_continuity.py)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import dataset_report  # noqa: E402
import target_continuity  # noqa: E402

from demo_gen.__main__ import main as demo_gen  # noqa: E402


def test_group_spread_counts_a_pi_flip():
    """Five targets a degree apart and two turned by pi about the approach axis: two flips."""
    base = Rotation.from_euler("xyz", [180, 0, 30], degrees=True)
    jitter = [Rotation.from_euler("z", d, degrees=True) for d in (0.0, 0.5, -0.7, 1.0, 0.2)]
    flipped = [Rotation.from_euler("z", 180 + d, degrees=True) for d in (0.3, -0.4)]
    rotations = np.stack([(base * j).as_matrix() for j in jitter + flipped])
    spread = target_continuity.group_spread(np.zeros((7, 3)), rotations)
    assert spread["flips"] == 2
    assert np.sort(spread["angles"])[4] < 2.0 and np.sort(spread["angles"])[5] > 178.0


def test_relative_targets_undo_the_anchor():
    """A target fixed in a moved and turned anchor's frame comes out the same for every anchor pose."""
    rng = np.random.default_rng(0)
    local_p, local_r = np.array([0.02, -0.05, 0.14]), Rotation.from_euler("xyz", [180, 0, 40], degrees=True)
    anchors, tcps = [], []
    for _ in range(5):
        r = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
        p = rng.uniform(-0.3, 0.3, 3)
        anchors.append([*p, *r.as_quat()])
        tcps.append([*(p + r.apply(local_p)), *(r * local_r).as_quat()])
    positions, rotations = target_continuity.relative_targets(np.array(tcps), np.array(anchors))
    np.testing.assert_allclose(positions, np.tile(local_p, (5, 1)), atol=1e-9)
    np.testing.assert_allclose(rotations, np.tile(local_r.as_matrix(), (5, 1, 1)), atol=1e-9)


@pytest.mark.parametrize("task", ["turn_tap", "push_buttons", "close_jar"])
def test_no_flip_remains(tmp_path, task):
    """Six demos of one variation (seeds from 0): every anchored target within a few degrees of its
    group's medoid in the anchor's frame; before the object-frame grasps, turn_tap flipped by pi in 22
    of 40 seeds."""
    args = ["--task", task, "--variation", "0", "--episodes", "6", "--workers", "1", "--out", str(tmp_path)]
    assert demo_gen(args) == 0
    row = target_continuity.task_continuity(tmp_path / task)
    assert row["groups"] >= 2 and row["unanchored"] == 0, row
    assert row["flips"] == 0 and row["rot_deg_max"] < 10.0, row
    if task == "close_jar":
        assert_reports_of_a_dataset(tmp_path, task)


def assert_reports_of_a_dataset(root: Path, task: str) -> None:
    """Both scripts' command lines on a real dataset: the markdown row, the JSON, and one error line
    (status 2) for a directory demo_gen has not finished."""
    out = root / "report.json"
    assert dataset_report.main([str(root / task), "--json", str(out)]) == 0
    row = json.loads(out.read_text())[0]
    assert row["task"] == task and row["kept"] == 6 and row["attempts"] >= 6 and row["seeds"][0] == 0, row
    assert target_continuity.main([str(root / task)]) == 0
    (root / "unfinished").mkdir()
    assert dataset_report.main([str(root / "unfinished")]) == 2
