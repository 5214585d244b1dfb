"""A long recipe in stages: a run ends on a time budget, and the next stage continues its schedule from
the exported checkpoint on a machine without the run directory (--init ... --init-continue)."""

import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from polarnet_ms import train
from polarnet_ms.data.cache import build_cache
from polarnet_ms.data.dataset import DemoDataset
from polarnet_ms.data.pointcloud import PointCloudConfig
from polarnet_ms.export import export
from polarnet_ms.model.polarnet import PolarNetConfig
from polarnet_ms.training.checkpoints import HEAD_INPUT_LAYER, HEAD_OUTPUT_LAYER, init_weights, resumed_config
from polarnet_ms.training.config import REWARM_STEPS, TrainConfig, TrainError
from polarnet_ms.training.optim import lr_factor

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import run_finished  # noqa: E402

TINY = ["--npoints", "512", "--width", "16", "--num-layers", "1", "--batch-episodes", "2", "--warmup-steps", "2",
        "--save-every", "2", "--log-every", "1"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory, small_dataset):
    demos = DemoDataset(small_dataset / "open_drawer")
    return build_cache([demos[i] for i in range(2)], "open_drawer", tmp_path_factory.mktemp("stages") / "cache",
                       PointCloudConfig(npoints=512))


def test_stop_after_hours_ends_the_run_with_a_checkpoint(cache, tmp_path):
    """A budget shorter than one step: the run ends after its first step, checkpointed, schedule unchanged."""
    assert train.main(["--datasets", str(cache), *TINY, "--num-steps", "6", "--stop-after-hours", "1e-9",
                       "--out", str(tmp_path / "run")]) == 0
    ck = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert ck["step"] == 1 and ck["train_config"]["num_steps"] == 6 and ck["wall_s"] > 0
    assert run_finished.main([str(tmp_path / "run" / "last.pt")]) == 1      # the staged recipe goes on


def test_init_continue_goes_on_with_the_schedule(cache, tmp_path, capsys):
    """Stage 1 stops at step 3 of 6 and is exported (float16, no optimiser); stage 2 starts there, from
    those weights, and ends at step 6 with the two stages' wall time added up."""
    args = ["--datasets", str(cache), *TINY, "--num-steps", "6"]
    assert train.main([*args, "--stop-after", "3", "--out", str(tmp_path / "s1")]) == 0
    export(tmp_path / "s1" / "last.pt", tmp_path / "stage1.pt")
    stage1 = torch.load(tmp_path / "stage1.pt", weights_only=True)
    assert train.main([*args, "--init", str(tmp_path / "stage1.pt"), "--init-continue", "--stop-after", "4",
                       "--out", str(tmp_path / "s2")]) == 0
    after_one = torch.load(tmp_path / "s2" / "last.pt", weights_only=True)
    assert after_one["step"] == 4 and after_one["wall_s"] > stage1["wall_s"]
    assert run_finished.main([str(tmp_path / "stage1.pt")]) == 2            # an export has no schedule state
    # one step at the re-warmed rate (1/REWARM_STEPS of the schedule's: ~2e-5 here) moved the weights, but
    # little (BatchNorm's running statistics are not weights)
    moved = max(float((after_one["model"][k].float() - v.float()).abs().max()) for k, v in stage1["model"].items()
                if v.is_floating_point() and "running" not in k)
    assert 0 < moved < 1e-3
    # where its run directory survived, the stage that began with --init-continue goes on with --resume
    assert train.main(["--out", str(tmp_path / "s2"), "--resume"]) == 0
    assert torch.load(tmp_path / "s2" / "last.pt", weights_only=True)["step"] == 6
    assert lr_factor(3, TrainConfig(num_steps=6, warmup_steps=2), 3) == pytest.approx(
        lr_factor(3, TrainConfig(num_steps=6, warmup_steps=2)) / REWARM_STEPS)
    capsys.readouterr()
    # a schedule the export has reached, or another length the command line does not name (the default
    # 100,000), is refused in one line before anything is written
    for schedule, out in ((["--num-steps", "3"], "s3"), ([], "s3b")):
        assert train.main([*args[:-2], *schedule, "--init", str(tmp_path / "stage1.pt"), "--init-continue",
                           "--out", str(tmp_path / out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "6-step schedule" in err and not (tmp_path / out).exists()
    assert train.main([*args, "--init-continue", "--out", str(tmp_path / "s4")]) == 2
    assert "give --init" in capsys.readouterr().err
    # a longer schedule, named: the stage continues into it at the export's step
    assert train.main([*args[:-1], "8", "--init", str(tmp_path / "stage1.pt"), "--init-continue",
                       "--stop-after", "4", "--out", str(tmp_path / "s5")]) == 0
    longer = torch.load(tmp_path / "s5" / "last.pt", weights_only=True)
    assert longer["step"] == 4 and longer["train_config"]["num_steps"] == 8


def test_resume_lengthens_the_schedule(cache, tmp_path, capsys):
    """A run stopped at step 3 of 4 is resumed with --num-steps 8: its learning rate follows the 8-step
    schedule from there (at step 5 half the peak, where the 4-step one had reached its floor), a plain
    --resume keeps the new end and finishes at step 8, and an end the run has passed is refused in one line."""
    args = ["--datasets", str(cache), *TINY]
    assert train.main([*args, "--num-steps", "4", "--stop-after", "3", "--out", str(tmp_path / "run")]) == 0
    assert train.main(["--out", str(tmp_path / "run"), "--resume", "--num-steps", "8", "--stop-after", "5"]) == 0
    ck = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert ck["step"] == 5 and ck["train_config"]["num_steps"] == 8
    assert ck["optimizer"]["param_groups"][0]["lr"] == pytest.approx(
        TrainConfig().lr * lr_factor(5, TrainConfig(num_steps=8, warmup_steps=2))) == pytest.approx(2.5e-4)
    assert run_finished.main([str(tmp_path / "run" / "last.pt")]) == 1
    assert train.main(["--out", str(tmp_path / "run"), "--resume"]) == 0
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=True)["step"] == 8
    capsys.readouterr()
    assert train.main(["--out", str(tmp_path / "run"), "--resume", "--num-steps", "7"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "at step 8 already" in err
    assert torch.load(tmp_path / "run" / "last.pt", weights_only=True)["step"] == 8


def test_resume_keeps_the_stage_budget_unless_given(tmp_path):
    """A resumed stage keeps the run's --stop-after-hours (the preset's 2.4 h) unless the command line
    gives another, like the rest of the run's config."""
    ck = {"train_config": {**asdict(TrainConfig(stop_after_hours=2.4, num_steps=3000))},
          "model_config": asdict(PolarNetConfig())}
    kept = resumed_config(TrainConfig(resume=True), ck, tmp_path / "last.pt", given={"resume", "out"})
    assert kept.stop_after_hours == 2.4 and kept.num_steps == 3000
    # a preset's values are not given: a resumed run keeps its own schedule under --preset
    kept = resumed_config(TrainConfig(resume=True, num_steps=3300), ck, tmp_path / "last.pt",
                          given={"resume", "out", "preset"})
    assert kept.num_steps == 3000
    changed = resumed_config(TrainConfig(resume=True, stop_after_hours=1.0), ck, tmp_path / "last.pt",
                             given={"resume", "out", "stop_after_hours"})
    assert changed.stop_after_hours == 1.0


def test_init_across_heads_copies_the_rows_that_mean_the_same():
    """A quaternion checkpoint without the collision output starts a run with Euler bins and the collision
    output: every shared layer and the open row are copied, the new rotation and collision rows are not."""
    from polarnet_ms.model.polarnet import PolarNet

    base = dict(in_channels=10, width=16, num_layers=1, text_dim=384)
    torch.manual_seed(0)
    old = PolarNet(PolarNetConfig(**base, collision_head=False, rotation_bins=0))
    torch.manual_seed(1)
    new_cfg = PolarNetConfig(**base, collision_head=True, rotation_bins=72)
    new = PolarNet(new_cfg)
    fresh = {k: v.clone() for k, v in new.state_dict().items()}
    ck = {"model": old.state_dict(), "model_config": asdict(old.cfg), "text_encoder": {"name": "minilm"}}
    init_weights(new, ck, "old.pt", asdict(new_cfg), "minilm")
    got, src = new.state_dict(), old.state_dict()
    layer = HEAD_OUTPUT_LAYER
    assert all(torch.equal(got[k], src[k]) for k in src if not k.startswith(layer))
    w = got[f"{layer}.weight"]                                             # (216 + 2, c) rows
    assert torch.equal(w[216], src[f"{layer}.weight"][4])                  # open: the quaternion's row 4
    assert torch.equal(w[:216], fresh[f"{layer}.weight"][:216])            # rotation bins: fresh
    assert torch.equal(w[217], fresh[f"{layer}.weight"][217])              # collision: fresh
    with pytest.raises(TrainError, match="another model config"):
        init_weights(PolarNet(PolarNetConfig(**{**base, "width": 8})), ck, "old.pt",
                           asdict(PolarNetConfig(**{**base, "width": 8})), "minilm")


def test_init_into_the_local_rotation_head_copies_the_pooled_columns():
    """A paper-head checkpoint starts a run with ``rotation_local``: the head's first layer keeps the pooled
    features' columns and initialises the local feature's; everything else is copied."""
    from polarnet_ms.model.polarnet import PolarNet

    base = dict(in_channels=10, width=16, num_layers=1, text_dim=384)
    torch.manual_seed(0)
    old = PolarNet(PolarNetConfig(**base))
    torch.manual_seed(1)
    new_cfg = PolarNetConfig(**base, rotation_local=True)
    new = PolarNet(new_cfg)
    fresh = {k: v.clone() for k, v in new.state_dict().items()}
    ck = {"model": old.state_dict(), "model_config": asdict(old.cfg), "text_encoder": {"name": "minilm"}}
    init_weights(new, ck, "old.pt", asdict(new_cfg), "minilm")
    got, src = new.state_dict(), old.state_dict()
    first = f"{HEAD_INPUT_LAYER}.weight"
    assert all(torch.equal(got[k], src[k]) for k in src if k != first)
    assert got[first].shape == (192, 24 * 16 + 16)
    assert torch.equal(got[first][:, :384], src[first])
    assert torch.equal(got[first][:, 384:], fresh[first][:, 384:])


def test_training_curve_reads_a_checkpoints_committed_versions(cache, tmp_path):
    """scripts/training_curve.py --history: each committed stage export becomes RUN/step_<N>.pt, N its step."""
    import subprocess

    import training_curve

    assert train.main(["--datasets", str(cache), *TINY, "--num-steps", "4", "--out", str(tmp_path / "run")]) == 0
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    for step in (2, 4):
        export(tmp_path / "run" / f"step_{step}.pt", repo / "stage.pt")
        subprocess.run([*git, "add", "stage.pt"], check=True)
        subprocess.run([*git, "commit", "-qm", f"stage to {step}"], check=True)
    assert training_curve.from_history(repo / "stage.pt", tmp_path / "curve") == [2, 4]
    written = sorted(p.name for p in (tmp_path / "curve").iterdir())
    assert written == ["step_2.pt", "step_4.pt"]
    assert torch.load(tmp_path / "curve" / "step_2.pt", weights_only=True)["step"] == 2
