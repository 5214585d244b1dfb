"""Training loop, checkpoints and the policy, end to end on synthetic episodes (CPU)."""

import numpy as np
import pytest
import torch

from polarnet_ms import train
from polarnet_ms.checkpoint import CHECKPOINT_SCHEMA, CheckpointError
from polarnet_ms.data.cache import build_cache
from polarnet_ms.data.dataset import DemoDataset
from polarnet_ms.data.pointcloud import PointCloudConfig
from polarnet_ms.policy import PolarNetPolicy
from polarnet_ms.training.checkpoints import resumed_config
from polarnet_ms.training.config import TrainConfig, TrainError
from polarnet_ms.training.data import Collate, WindowDataset, hold_out
from polarnet_ms.training.loop import forward
from polarnet_ms.training.loss import heatmap_target, polarnet_loss
from polarnet_ms.training.optim import lr_factor, make_optimizer

TINY = ["--npoints", "512", "--width", "16", "--num-layers", "1", "--batch-episodes", "2"]


@pytest.fixture(scope="module")
def data(tmp_path_factory, small_dataset):
    """Real keysteps: 2 open_drawer demos from demo_gen (3 training keysteps each)."""
    root = tmp_path_factory.mktemp("data")
    demos = DemoDataset(small_dataset / "open_drawer")
    eps = [demos[i] for i in range(2)]
    cache = build_cache(eps, "open_drawer", root / "cache", PointCloudConfig(npoints=512))
    return root, eps, cache


@pytest.fixture(scope="module")
def overfit(data):
    """600 steps on 2 real episodes (6 training keysteps), the optimised path (bf16 where native, fused
    layers, geometry in a loader worker) on one thread, so that the run is the same whatever the load
    -- trained once, shared by the tests below."""
    root, eps, cache = data
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rc = train.main(["--datasets", str(cache), "--out", str(root / "run"), *TINY, "--num-steps", "600",
                         "--warmup-steps", "10", "--lr", "3e-3", "--save-every", "100", "--log-every", "20"])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0
    return root / "run" / "last.pt"


def test_rotation_loss_is_sign_symmetric():
    q = torch.nn.functional.normalize(torch.randn(4, 4), dim=-1)
    target = torch.cat([torch.zeros(4, 3), q, torch.ones(4, 1)], 1)
    out = {"pos": torch.zeros(4, 3), "open_logit": torch.full((4,), 20.0)}
    _, same = polarnet_loss(dict(out, quat=q), target)
    _, flipped = polarnet_loss(dict(out, quat=-q), target)
    _, other = polarnet_loss(dict(out, quat=q.roll(1, dims=1)), target)
    assert same["rot"] == pytest.approx(0.0, abs=1e-12) and flipped["rot"] == pytest.approx(0.0, abs=1e-12)
    assert other["rot"] > 0.01 and same["pos"] == 0.0 and same["open"] < 1e-6


def test_heatmap_loss_is_zero_at_its_goal_and_pulls_the_heatmap_toward_the_target():
    """--heatmap-loss: KL(goal || heatmap), the goal a Gaussian about the target over the cloud's points;
    off (weight 0, the paper's configs) it adds no term."""
    g = torch.Generator().manual_seed(0)
    points = torch.rand(2, 64, 3, generator=g)
    target = torch.cat([points[:, 5] + 0.001, torch.tensor([[0, 0, 0, 1.0, 1, 0]] * 2)], 1)  # near point 5
    goal = heatmap_target(points, target[:, :3], 0.02)
    assert torch.allclose(goal.exp().sum(-1), torch.ones(2)) and (goal.argmax(-1) == 5).all()
    base = {"pos": target[:, :3], "quat": target[:, 3:7], "open_logit": torch.full((2,), 20.0), "points": points}
    _, parts = polarnet_loss(dict(base, heatmap_log=goal), target, heatmap_weight=2.0)
    assert parts["heatmap"] == pytest.approx(0.0, abs=1e-6)
    assert "heatmap" not in polarnet_loss(dict(base, heatmap_log=goal), target)[1]
    logits = torch.zeros(2, 64, requires_grad=True)                    # a flat heatmap
    loss, parts = polarnet_loss(dict(base, heatmap_log=logits.log_softmax(-1)), target, heatmap_weight=1.0)
    assert parts["heatmap"] > 1.0
    loss.backward()
    assert (logits.grad.argmin(-1) == 5).all()                          # descent raises the goal's point most


def test_position_loss_weights_the_position_mse_only():
    """--position-loss w: w x the position MSE (m^2); the other terms are unchanged."""
    target = torch.tensor([[0.1, 0.2, 0.3, 0, 0, 0, 1.0, 1, 0]])
    out = {"pos": torch.tensor([[0.1, 0.2, 0.35]]), "quat": torch.tensor([[0.0, 0, 0.6, 0.8]]),
           "open_logit": torch.tensor([0.5])}
    _, one = polarnet_loss(out, target)
    total, hundred = polarnet_loss(out, target, position_weight=100.0)
    assert one["pos"] == pytest.approx(0.05 ** 2 / 3) and hundred["pos"] == pytest.approx(100 * one["pos"])
    assert hundred["rot"] == one["rot"] and hundred["open"] == one["open"]
    assert float(total) == pytest.approx(sum(hundred.values()))


def test_heatmap_error_is_that_of_the_heatmaps_mean_point():
    """Validation's heatmap_cm: the position without offsets (the heatmap-weighted mean of the points)."""
    from polarnet_ms.training.loss import prediction_errors

    out = {"pos": torch.tensor([[0.05, 0.03, 0.1]]), "quat": torch.tensor([[0.0, 0, 0, 1]]),
           "open_logit": torch.tensor([1.0]), "heatmap": torch.tensor([[0.5, 0.5]]),
           "points": torch.tensor([[[0.0, 0, 0], [0.1, 0, 0]]])}
    errs = prediction_errors(out, torch.tensor([[0.05, 0.03, 0, 0, 0, 0, 1, 1, 0]]))
    assert float(errs["heatmap_cm"][0]) == pytest.approx(3.0) and float(errs["pos_cm"][0]) == pytest.approx(10.0)


@pytest.mark.parametrize("flags", [["--heatmap-loss", "-1"], ["--heatmap-sigma", "0"], ["--position-loss", "-2"]])
def test_bad_loss_weights_are_a_one_line_error(flags, capsys):
    from polarnet_ms.training.cli import parse_command

    with pytest.raises(SystemExit):
        parse_command(["--datasets", "d", *flags])
    assert "error: --heatmap-loss and --position-loss take weights >= 0" in capsys.readouterr().err


def test_model_reports_its_points_in_world_metres():
    from polarnet_ms.model import build_polarnet

    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1, text_dim=16).eval()
    fts = torch.randn(2, 128, 10)
    center, radius = torch.tensor([[0.3, -0.1, 0.9]] * 2), torch.tensor([0.5, 0.8])
    with torch.no_grad():
        out = model(fts, center, radius, torch.arange(2), torch.tensor([[0.1, 0, 1, 1, 0, 0, 0, 1.0]] * 2),
                    torch.randn(2, 3, 16), torch.ones(2, 3, dtype=torch.bool))
    torch.testing.assert_close(out["points"], fts[..., :3] * radius.view(2, 1, 1) + center.unsqueeze(1))
    torch.testing.assert_close(out["heatmap_log"].exp(), out["heatmap"])


def test_lr_schedule_and_decay_groups():
    cfg = TrainConfig(num_steps=100, warmup_steps=10)
    assert lr_factor(5, cfg) == 0.5 and lr_factor(10, cfg) == 1.0
    assert lr_factor(55, cfg) == pytest.approx(0.5) and lr_factor(100, cfg) == 1e-5
    model = torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.LayerNorm(3))
    decay, no_decay = make_optimizer(model, cfg).param_groups
    assert len(decay["params"]) == 2 and decay["weight_decay"] == 0.001   # both weights, incl. LayerNorm
    assert len(no_decay["params"]) == 2 and no_decay["weight_decay"] == 0.0


def test_overfits_training_keysteps(overfit, data):
    """Untrained, the position error is ~30 cm. Measured after training, on 3 pairs of real open_drawer
    demos, 1 and 2 threads, bf16 and fp32 (5 runs): mean 1.05-1.75 cm, max 1.4-3.7 cm (the policy draws
    its own 512-point sample, not one seen in training). The bounds keep a margin of 1.6x over the
    worst run."""
    _, eps, _ = data
    policy = PolarNetPolicy.from_checkpoint(str(overfit))
    errors = [np.linalg.norm(policy.act(ep.keysteps[k], ep.instructions[0], k)[:3] - ep.actions()[k, :3])
              for ep in eps for k in range(len(ep.keysteps) - 1)]
    assert np.mean(errors) < 0.028 and max(errors) < 0.06, errors
    opens = [policy.act(ep.keysteps[k], ep.instructions[0], k)[7] for ep in eps for k in range(3)]
    assert opens == [ep.actions()[k, 7] for ep in eps for k in range(3)]
    flags = [policy.act(ep.keysteps[k], ep.instructions[0], k)[8] for ep in eps for k in range(len(ep.keysteps) - 1)]
    assert flags == [ep.actions()[k, 8] for ep in eps for k in range(len(ep.keysteps) - 1)]
    assert (overfit.parent / "tb").is_dir()


def test_position_errors_split_the_error_by_the_targets_distance_from_the_cloud(overfit, data, small_dataset,
                                                                                 tmp_path):
    """scripts/position_errors.py: the same teacher-forced errors as the policy's, split into bands."""
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    try:
        import position_errors
    finally:
        sys.path.pop(0)
    _, eps, _ = data
    policy = PolarNetPolicy.from_checkpoint(str(overfit))
    errors = [100 * np.linalg.norm(policy.act(ep.keysteps[k], ep.instructions[0], k)[:3] - ep.actions()[k, :3])
              for ep in eps for k in range(len(ep.keysteps) - 1)]
    assert position_errors.main(["--ckpt", str(overfit), "--episodes", "2", "--json", str(tmp_path / "p.json"),
                                 str(small_dataset / "open_drawer")]) == 0
    report = json.loads((tmp_path / "p.json").read_text())["tasks"]["open_drawer"]
    assert report["keysteps"] == len(errors) and report["pos_cm"] == pytest.approx(np.median(errors), abs=0.01)
    assert sum(b["keysteps"] for b in report["bands"]) == len(errors) and report["heatmap_cm"] > 0
    assert position_errors.main(["--ckpt", str(tmp_path / "missing.pt"), str(small_dataset / "open_drawer")]) == 2


def test_loss_gradients_measures_each_term_on_the_trunk_and_the_heads(data):
    """scripts/loss_gradients.py: one gradient per term; the heads' own weights add to the trunk's."""
    import sys
    from pathlib import Path

    from polarnet_ms.data.cache import load_episode
    from polarnet_ms.model import build_polarnet

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    try:
        import loss_gradients
    finally:
        sys.path.pop(0)
    _, _, cache = data
    ds = WindowDataset([(cache, 0), (cache, 1)], {s: torch.randn(4, 384) for i in (0, 1) for s in
                       load_episode(cache, i)["info"]["instructions"]}, 512, 3)
    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1).train()
    batch = Collate(model.cfg)([ds[(0, 7)], ds[(1, 8)]])
    grads = loss_gradients.term_gradients(model, batch, TrainConfig(heatmap_loss=1.0, position_loss=100.0), seed=3)
    assert {"pos", "rot", "open", "heatmap"} <= set(grads)
    assert all(0 < g["trunk"] < g["grad"] and g["loss"] > 0 for g in grads.values()), grads
    torch.manual_seed(3)                                     # the same dropout masks (the fusion's)
    with torch.no_grad():
        pos = forward(model, batch, "cpu")["pos"]
    assert grads["pos"]["loss"] == pytest.approx(float(((pos - batch["target"][:, :3]) ** 2).mean()), rel=1e-4)


def test_checkpoint_round_trip_and_action_format(overfit, data):
    _, eps, _ = data
    a = PolarNetPolicy.from_checkpoint(str(overfit))
    b = PolarNetPolicy.from_checkpoint(str(overfit))
    ks = eps[1].keysteps[2]
    out_a, out_b = a.act(ks, eps[1].instructions[1], 2), b.act(ks, eps[1].instructions[1], 2)
    np.testing.assert_array_equal(out_a, out_b)
    assert out_a.shape == (9,) and out_a[7] in (0.0, 1.0) and out_a[8] in (0.0, 1.0)
    assert np.linalg.norm(out_a[3:7]) == pytest.approx(1.0, abs=1e-6)
    ck = torch.load(overfit, weights_only=True)
    assert ck["step"] == 600 and ck["schema"] == CHECKPOINT_SCHEMA and ck["versions"]["torch"]
    assert ck["model_config"]["text_dim"] == 384 and ck["tasks"] == ["open_drawer"]
    assert ck["keeps_table_points"] == {"open_drawer": False}


def test_resume_continues_from_checkpoint(data, tmp_path, capsys):
    _, _, cache = data
    args = ["--datasets", str(cache), *TINY, "--num-steps", "4", "--warmup-steps", "2", "--save-every", "2"]
    assert train.main([*args, "--out", str(tmp_path / "a")]) == 0
    full = torch.load(tmp_path / "a" / "last.pt", weights_only=True)
    assert train.main([*args, "--out", str(tmp_path / "b"), "--stop-after", "3"]) == 0  # the same schedule, cut
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["step"] == 3
    assert train.main([*args, "--out", str(tmp_path / "b"), "--resume"]) == 0
    resumed = torch.load(tmp_path / "b" / "last.pt", weights_only=True)
    assert resumed["step"] == 4
    for k, v in full["model"].items():
        torch.testing.assert_close(resumed["model"][k], v, rtol=1e-4, atol=1e-5)
    assert train.main([*args, "--out", str(tmp_path / "b"), "--resume", "--stop-after", "2"]) == 2
    assert "already at step 4" in capsys.readouterr().err


def test_resume_takes_the_schedule_and_data_from_the_checkpoint(data, tmp_path, capsys):
    """--resume continues the run it resumes: the README's "go on" (only --out, --resume, --stop-after)
    keeps the run's 4-step schedule and its data; a flag that contradicts the run is one error line, and
    the checkpoint stays as it was."""
    _, _, cache = data
    out = tmp_path / "run"
    assert train.main(["--datasets", str(cache), "--out", str(out), *TINY, "--num-steps", "4", "--warmup-steps", "1",
                       "--save-every", "100", "--num-workers", "0", "--stop-after", "1"]) == 0
    assert train.main(["--out", str(out), "--resume", "--stop-after", "2"]) == 0
    ck = torch.load(out / "last.pt", weights_only=True)
    assert ck["step"] == 2 and ck["train_config"]["num_steps"] == 4 and ck["train_config"]["datasets"] == [str(cache)]
    assert ck["model_config"]["width"] == 16 and ck["train_config"]["stop_after"] == 2
    schedule = TrainConfig(num_steps=4, warmup_steps=1)
    assert ck["optimizer"]["param_groups"][0]["lr"] == pytest.approx(5e-4 * lr_factor(2, schedule))
    capsys.readouterr()
    for flags, said in ((["--warmup-steps", "3"], "--warmup-steps 3 (the run: 1) contradicts it"),
                        (["--preset", "cpu2h"], "--preset cpu2h (the run: '') contradicts it"),
                        (["--datasets", str(tmp_path)], "--datasets"), (["--lr", "1e-3"], "--lr 0.001")):
        assert train.main(["--out", str(out), "--resume", *flags]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: --resume continues the run") and said in err and "\n" not in err, err
    # --num-steps may change (a longer schedule), but not to an end the run has reached
    assert train.main(["--out", str(out), "--resume", "--num-steps", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --resume --num-steps 2") and "at step 2 already" in err and "\n" not in err, err
    assert torch.load(out / "last.pt", weights_only=True)["step"] == 2
    again = ["--datasets", str(cache), *TINY, "--num-steps", "4", "--warmup-steps", "1", "--num-workers", "0"]
    flags, given = train.parse_command(["--out", str(out), "--resume", *again])
    cfg = resumed_config(flags, ck, out / "last.pt", given)
    assert cfg.num_steps == 4 and cfg.save_every == 100   # the run's whole command line, repeated, is no clash


def test_presets_yield_to_flags_however_they_are_spelled():
    """A flag given with the preset wins, whether spelt out, with '=', or abbreviated as argparse allows."""
    assert train.parse_args(["--preset", "cpu2h"]).num_steps == 1800
    for flags in (["--num-steps", "500"], ["--num-steps=500"], ["--num-step", "500"], ["--num-s=500"]):
        cfg = train.parse_args(["--preset", "cpu2h", *flags])
        assert cfg.num_steps == 500 and cfg.warmup_steps == 100 and cfg.save_every == 100, flags
    assert train.parse_args(["--prese", "cpu4h", "--save-ev", "7"]).save_every == 7
    assert train.parse_command(["--preset", "cpu2h", "--warm", "5"])[1] == {"preset", "warmup_steps"}


def test_val_fraction_holds_out_from_every_dataset(data, small_dataset, tmp_path):
    """--val-fraction with two datasets: the last episodes of each are held out (at least one each), so
    both tasks are validated; a dataset that would keep no training episode is an error."""
    import json
    from pathlib import Path

    _, _, cache = data
    ds = DemoDataset(small_dataset / "push_buttons")
    other = build_cache([ds[0], ds[1]], "push_buttons", tmp_path / "push_buttons", PointCloudConfig(npoints=512))
    out = tmp_path / "run"
    assert train.main(["--datasets", str(cache), str(other), "--val-fraction", "0.5", "--out", str(out), *TINY,
                       "--num-steps", "1", "--warmup-steps", "1", "--num-workers", "0"]) == 0
    row = json.loads((out / "val.jsonl").read_text().splitlines()[0])
    assert set(row["per_task"]) == {"open_drawer", "push_buttons"}
    a, b = Path("a"), Path("b")
    kept, held = hold_out([(a, {"num_episodes": 10}), (b, {"num_episodes": 3})], 0.2)
    assert held == [(a, 8), (a, 9), (b, 2)] and len(kept) == 10
    with pytest.raises(TrainError, match="no training episodes of b"):
        hold_out([(a, {"num_episodes": 10}), (b, {"num_episodes": 1})], 0.2)


def test_bad_inputs_give_one_line_errors(data, tmp_path, capsys):
    root, _, cache = data
    assert train.main(["--datasets", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "not found" in err and "\n" not in err
    assert train.main(["--datasets", str(cache), "--out", str(tmp_path / "y"), "--resume"]) == 2
    assert capsys.readouterr().err.startswith("error: checkpoint")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        PolarNetPolicy.from_checkpoint(str(bad))
    torch.save({"schema": 999}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="schema 999"):
        PolarNetPolicy.from_checkpoint(str(tmp_path / "future.pt"))
    assert train.main(["--datasets", str(cache), "--out", str(tmp_path / "z"), "--no-use-rgb"]) == 2
    assert "another point-cloud config" in capsys.readouterr().err


def test_precomputed_geometry_batches_match_model(data):
    _, _, cache = data
    from polarnet_ms.data.cache import load_episode
    from polarnet_ms.model import build_polarnet
    ds = WindowDataset([(cache, 0), (cache, 1)], {s: torch.randn(4, 384) for s in
                       load_episode(cache, 0)["info"]["instructions"]}, 512, 3)
    model = build_polarnet(width=8, num_layers=1).eval()
    windows = [ds[(0, 7)], ds[(1, 8)]]
    assert [len(w) for w in windows] == [3, 3] and windows[0][0]["step_id"] <= 1
    batch = Collate(model.cfg)(windows)
    assert batch["fts"].shape == (6, 512, 10) and batch["target"].shape == (6, 9) and batch["state"].shape == (6, 8)
    with torch.no_grad():
        a = forward(model, batch, "cpu")
        b = forward(model, {k: v for k, v in batch.items() if k != "geometry"}, "cpu")
    torch.testing.assert_close(a["pos"], b["pos"])


def test_export_keeps_the_policy_in_half_the_bytes(overfit, data, tmp_path):
    from polarnet_ms import export

    _, eps, _ = data
    info = export.export(overfit, tmp_path / "shipped.pt")
    ck = torch.load(tmp_path / "shipped.pt", weights_only=True)
    assert ck["weights_only"] and "optimizer" not in ck and ck["step"] == 600
    assert all(v.dtype == torch.float16 for v in ck["model"].values() if v.is_floating_point())
    assert info["bytes"] < 0.6 * overfit.stat().st_size / 3           # Adam's two moments and fp32 gone
    full = PolarNetPolicy.from_checkpoint(str(overfit))
    half = PolarNetPolicy.from_checkpoint(str(tmp_path / "shipped.pt"))
    for k in range(3):
        keystep, instruction = eps[0].keysteps[k], eps[0].instructions[0]
        a, b = full.act(keystep, instruction, k), half.act(keystep, instruction, k)
        assert np.linalg.norm(a[:3] - b[:3]) < 0.005 and a[7] == b[7]
    assert export.main(["--ckpt", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "x.pt")]) == 2


def test_validation_reports_every_task_and_their_pool(small_dataset, tmp_path):
    """--val-datasets: held-out errors at each checkpoint, pooled and per task, in val.jsonl and TensorBoard."""
    import json

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    datasets = [str(small_dataset / "open_drawer"), str(small_dataset / "push_buttons")]
    out = tmp_path / "run"
    assert train.main(["--datasets", *datasets, "--val-datasets", *datasets, "--out", str(out), *TINY,
                       "--num-steps", "2", "--warmup-steps", "1", "--save-every", "1", "--num-workers", "0",
                       "--cache-root", str(tmp_path / "cache")]) == 0
    rows = [json.loads(line) for line in (out / "val.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2]
    for row in rows:
        per_task = row["per_task"]
        assert set(per_task) == {"open_drawer", "push_buttons"}
        assert row["keysteps"] == sum(t["keysteps"] for t in per_task.values()) > 0
        assert all(t["pos_cm_median"] > 0 and 0 <= t["open_acc"] <= 1 for t in per_task.values())
        assert all(t["heatmap_cm_median"] > 0 for t in per_task.values())     # the heatmap's mean point
        worst = max(t["pos_cm_mean"] for t in per_task.values())
        assert min(t["pos_cm_mean"] for t in per_task.values()) <= row["pos_cm_mean"] <= worst
    acc = EventAccumulator(str(out / "tb"))
    acc.Reload()
    assert {"val/pos_cm_median", "val_open_drawer/pos_cm_median", "val_push_buttons/rot_deg_median"} <= set(
        acc.Tags()["scalars"])


def test_init_starts_from_an_exported_checkpoint(overfit, data, tmp_path, capsys):
    from polarnet_ms import export

    _, _, cache = data
    export.export(overfit, tmp_path / "shipped.pt")
    shipped = torch.load(tmp_path / "shipped.pt", weights_only=True)["model"]
    args = ["--datasets", str(cache), "--num-steps", "1", "--warmup-steps", "10", "--save-every", "1"]
    assert train.main([*args, *TINY, "--out", str(tmp_path / "warm"), "--init", str(tmp_path / "shipped.pt")]) == 0
    assert train.main([*args, *TINY, "--out", str(tmp_path / "cold")]) == 0
    warm = torch.load(tmp_path / "warm" / "last.pt", weights_only=True)["model"]
    cold = torch.load(tmp_path / "cold" / "last.pt", weights_only=True)["model"]
    weights = [k for k, v in shipped.items() if v.is_floating_point() and "running_" not in k]  # not BN statistics
    # step 0 of the warm-up runs at 1e-5 of the peak rate, moving a weight by ~1e-8: the run starts where the
    # export ended
    assert max((warm[k] - shipped[k].float()).abs().max().item() for k in weights) < 1e-3
    assert max((cold[k] - shipped[k].float()).abs().max().item() for k in weights) > 0.05
    narrow = [a if a != "16" else "8" for a in TINY]
    capsys.readouterr()
    assert train.main([*args, *narrow, "--out", str(tmp_path / "x"), "--init", str(tmp_path / "shipped.pt")]) == 2
    err = capsys.readouterr().err.strip()  # one line, before any cache is read: the width it needs
    assert err.startswith("error:") and "another shape than this run's: pass --width 16" in err and "\n" not in err


def test_instruction_sensitivity_measures_how_far_the_instruction_moves_the_target():
    import importlib.util
    from pathlib import Path
    from types import SimpleNamespace

    script = Path(__file__).parents[1] / "scripts" / "training_report.py"
    spec = importlib.util.spec_from_file_location("training_report", script)
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)

    class OneCmPerCharacter:  # a policy whose first target is x = len(instruction) cm
        def act(self, keystep, instruction, step, task=None):
            return np.array([len(instruction) / 100, 0, 0, 0, 0, 0, 1, 1.0])

    def episode(variation, text, target_x):
        return SimpleNamespace(variation=variation, instructions=[text], keysteps=[None], task="t",
                               actions=lambda: np.array([[target_x, 0, 0, 0, 0, 0, 1, 1.0]]))

    eps = [episode(0, "abc", 0.03), episode(1, "abcdefg", 0.05), episode(1, "abcdefg", 0.07)]
    out = report.instruction_sensitivity(OneCmPerCharacter(), eps)
    assert out["pairs"] == 3 and out["shift_cm_mean"] == pytest.approx(4.0)  # |3 - 7| cm, each pair
    assert out["first_keystep_error_cm_median"] == pytest.approx(0.0, abs=1e-9)  # errors 0, 2, 0 cm
    assert report.instruction_sensitivity(OneCmPerCharacter(), eps[1:])["shift_cm_mean"] is None


def test_keystep_errors_sets_each_keystep_error_beside_the_episode_outcome():
    import importlib.util
    from pathlib import Path
    from types import SimpleNamespace

    script = Path(__file__).parents[1] / "scripts" / "keystep_errors.py"
    spec = importlib.util.spec_from_file_location("keystep_errors", script)
    errors = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(errors)

    class TwoCmHigh:  # predicts each keystep's target 2 cm above it, rotation and open state right
        def act(self, keystep, instruction, step, task=None):
            return np.array([0.1 * (step + 1), 0, 0.02, 0, 0, 0, 1, 1.0])

    targets = np.array([[0.1, 0, 0, 0, 0, 0, 1, 1.0], [0.2, 0, 0, 0, 0, 0, 1, 1.0]])
    ep = SimpleNamespace(task="t", instructions=["x"], keysteps=[None, None], actions=lambda: targets)
    rows = errors.keystep_errors(TwoCmHigh(), ep)
    assert [r["pos_cm"] for r in rows] == [2.0, 2.0] and [r["dz_cm"] for r in rows] == [2.0, 2.0]
    assert all(r["rot_deg"] == 0 and r["open_ok"] for r in rows)
    good, bad = dict(pos_cm=1.0, dz_cm=0.0, rot_deg=5.0), dict(pos_cm=4.0, dz_cm=3.0, rot_deg=20.0)
    out = errors.summary([dict(success=True, keysteps=[good]), dict(success=True, keysteps=[bad, good]),
                          dict(success=False, keysteps=[bad]), dict(success=None, keysteps=[good])])
    assert out["success"]["episodes"] == 2 and out["success"]["keysteps"][0]["pos_cm"] == 2.5
    assert out["success"]["keysteps"][1] == good            # only the second episode reaches keystep 1
    assert out["failure"] == dict(episodes=1, keysteps=[bad])  # not evaluated: in neither group
