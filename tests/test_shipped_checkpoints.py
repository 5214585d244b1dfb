"""The checkpoints shipped in checkpoints/ (docs/RESULTS.md): they load and act in an evaluation episode."""

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

import task_defs
from eval import harness
from eval.agents import PolarNetAgent
from polarnet_ms.checkpoint import load_checkpoint

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


MULTITASK3 = ["open_drawer", "push_buttons", "turn_tap"]


@pytest.mark.parametrize("name, tasks, task", [("open_drawer.pt", ["open_drawer"], "open_drawer"),
                                               *(("multitask3.pt", MULTITASK3, t) for t in MULTITASK3),
                                               ("multitask18.pt", sorted(task_defs.TASKS), "put_money_in_safe")])
def test_shipped_checkpoint_runs_an_evaluation_episode(name, tasks, task, make_env):
    path = SHIPPED / name
    assert path.stat().st_size < 30 * 2**20
    ck = torch.load(path, map_location="cpu", weights_only=True)   # tensors and plain data only
    assert ck["weights_only"] and sorted(set(ck["tasks"])) == tasks and "optimizer" not in ck
    assert load_checkpoint(path)["step"] == ck["step"]                 # and they pass every check of the loader
    agent = PolarNetAgent(str(path))
    row = harness.run_episode(make_env(task), agent, task, 1_000_000, harness.EpisodeConfig(max_steps=2))
    assert row["keysteps"] >= 1 and not row["reason"].startswith("error")
    assert row["time_s"]["policy"] > 0 and row["time_s"]["rendering"] > 0


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_reproducing_the_shipped_result_writes_only_under_runs():
    """`make reproduce-open-drawer` (dry run): every file it writes is under runs/ (its demos under data/);
    the shipped checkpoint is only read, evaluated beside the reproduced one and compared with it."""
    dry = subprocess.run(["make", "-n", "reproduce-open-drawer"], cwd=SHIPPED.parent, capture_output=True, text=True,
                         check=True).stdout
    commands = [shlex.split(c) for c in dry.replace("\\\n", " ").splitlines()]
    written = [c[i + 1] for c in commands for i, tok in enumerate(c[:-1]) if tok in ("--out", "--png")]
    assert len(written) >= 6 and all(w.startswith(("runs/", "data/")) for w in written), written
    for c in commands:   # checkpoints/ and docs/ appear only as what a command reads
        for prev, tok in zip(["", *c], c):
            assert c[0] == "echo" or not tok.startswith(("checkpoints/", "docs/")) or prev == "--ckpt", c
    read = [c[i + 1] for c in commands for i, tok in enumerate(c[:-1]) if tok == "--ckpt"]
    assert "checkpoints/open_drawer.pt" in read
    compare = next(c for c in commands if c[1:3] == ["-m", "eval.compare"])
    assert len([a for a in compare if a.startswith("runs/eval/")]) == 2


def test_an_evaluation_does_not_depend_on_the_worker_count(tmp_path):
    """turn_tap_probe.pt on test seed 1,000,024: the same episode with 1 worker and with 2. With the torch
    threads split by core count, its forward passes summed in another order with 1 worker (2 threads) and
    the episode ended otherwise (success at keystep 11 against 25 keysteps without); one thread per worker
    makes the row the same."""
    import json

    from eval import mtmv

    rows = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert mtmv.main(["--ckpt", str(SHIPPED / "turn_tap_probe.pt"), "--tasks", "turn_tap", "--seed", "1000024",
                          "--episodes", "1", "--workers", str(workers), "--out", str(out)]) == 0
        row = json.loads((out / "results.jsonl").read_text().splitlines()[0])
        rows.append({k: v for k, v in row.items() if k not in ("wall_s", "time_s")})
    assert rows[0] == rows[1]
