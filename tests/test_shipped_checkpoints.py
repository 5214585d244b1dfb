"""The checkpoints shipped in checkpoints/ (docs/RESULTS.md): they load and act in an evaluation episode."""

from pathlib import Path

import pytest
import torch

from eval import harness
from eval.agents import PolarNetAgent

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


MULTITASK3 = ["open_drawer", "push_buttons", "turn_tap"]


@pytest.mark.parametrize("name, tasks, task", [("open_drawer.pt", ["open_drawer"], "open_drawer"),
                                               *(("multitask3.pt", MULTITASK3, t) for t in MULTITASK3)])
def test_shipped_checkpoint_runs_an_evaluation_episode(name, tasks, task, make_env):
    path = SHIPPED / name
    assert path.stat().st_size < 30 * 2**20
    ck = torch.load(path, map_location="cpu", weights_only=False)
    assert ck["weights_only"] and sorted(set(ck["tasks"])) == tasks and "optimizer" not in ck
    agent = PolarNetAgent(str(path))
    row = harness.run_episode(make_env(task), agent, task, 1_000_000, harness.EpisodeConfig(max_steps=2))
    assert row["keysteps"] >= 1 and not row["reason"].startswith("error")
    assert row["time_s"]["policy"] > 0 and row["time_s"]["rendering"] > 0
