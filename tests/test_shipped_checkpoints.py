"""The checkpoints shipped in checkpoints/ (docs/RESULTS.md): they load and act in an evaluation episode."""

from pathlib import Path

import pytest
import torch

from eval import harness
from eval.agents import PolarNetAgent

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


@pytest.mark.parametrize("name, tasks", [("open_drawer.pt", ["open_drawer"])])
def test_shipped_checkpoint_runs_an_evaluation_episode(name, tasks, make_env):
    path = SHIPPED / name
    assert path.stat().st_size < 30 * 2**20
    ck = torch.load(path, map_location="cpu", weights_only=False)
    assert ck["weights_only"] and ck["tasks"] == tasks and "optimizer" not in ck
    agent = PolarNetAgent(str(path))
    row = harness.run_episode(make_env(tasks[0]), agent, tasks[0], 1_000_000, harness.EpisodeConfig(max_steps=2))
    assert row["keysteps"] >= 1 and not row["reason"].startswith("error")
    assert row["time_s"]["policy"] > 0 and row["time_s"]["rendering"] > 0
