"""Distributed training on CPU: torchrun, two processes, gloo — on real open_drawer keysteps."""

import json
import subprocess
import sys

import torch

from polarnet_ms.training.data import StepSampler

TINY = ["--npoints", "512", "--width", "16", "--num-layers", "1", "--batch-episodes", "1", "--num-workers", "0"]


def test_step_sampler_shards_episodes_across_ranks():
    samplers = [StepSampler(10, 3, seed=7, rank=r, world=2, start=0, num_steps=5) for r in range(2)]
    for a, b in zip(*samplers):
        eps_a, eps_b = {e for e, _ in a}, {e for e, _ in b}
        assert len(eps_a) == 3 and len(eps_b) == 3 and not eps_a & eps_b
    single = list(StepSampler(10, 6, seed=7, rank=0, world=1, start=0, num_steps=5))
    pairs = [a + b for a, b in zip(*samplers)]
    assert single == pairs                      # the global batch does not depend on the world size
    resumed = list(StepSampler(10, 3, seed=7, rank=1, world=2, start=3, num_steps=5))
    assert resumed == list(samplers[1])[3:]


def torchrun(*args) -> list[dict]:
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                          "-m", "polarnet_ms.train", *map(str, args)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]


def test_torchrun_two_ranks_stay_in_sync_and_resume(small_dataset, tmp_path):
    out = tmp_path / "ddp"
    common = ["--datasets", small_dataset / "open_drawer", "--out", out, *TINY, "--save-every", "2",
              "--warmup-steps", "1", "--cache-root", tmp_path / "cache"]
    first = torchrun(*common, "--num-steps", "3", "--stop-after", "2")
    assert sorted(r["rank"] for r in first) == [0, 1], first
    assert all(r["world_size"] == 2 and r["ranks_in_sync"] for r in first), first
    ck = torch.load(out / "last.pt", weights_only=True)
    assert ck["step"] == 2 and (out / "step_2.pt").exists()
    resumed = torchrun(*common, "--resume")    # the run's own command line: its 3-step schedule
    assert sorted(r["rank"] for r in resumed) == [0, 1], resumed
    assert all(r["step"] == 3 and r["ranks_in_sync"] for r in resumed), resumed
    after = torch.load(out / "last.pt", weights_only=True)
    assert after["step"] == 3
    changed = [k for k, v in after["model"].items() if v.is_floating_point() and not torch.equal(v, ck["model"][k])]
    assert changed                              # the resumed step trained
