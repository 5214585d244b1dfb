"""PolarNet model: geometry against brute force, shapes through every stage, parameter count."""

import copy
import functools
import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from polarnet_ms.model import build_polarnet, geometry
from polarnet_ms.model.geometry import (
    Geometry,
    _torch_geometry,
    ball_query,
    ball_query_numpy,
    build_geometry,
    farthest_point_sample,
    fps_numpy,
    pairwise_sq_dist,
    three_nn_numpy,
    three_nn_weights,
)
from polarnet_ms.model.pointnext import LinearBN, SetAbstraction
from polarnet_ms.model.rotation import quat_to_euler_xyz


def brute_fps(p: np.ndarray, m: int) -> list[int]:
    chosen = [0]
    for _ in range(m - 1):
        d = np.min([((p - p[c]) ** 2).sum(1) for c in chosen], axis=0)
        chosen.append(int(np.argmax(d)))
    return chosen


def test_fps_matches_brute_force():
    pos = torch.rand(2, 200, 3, generator=torch.Generator().manual_seed(0))
    idx = farthest_point_sample(pos, 50)                               # batched torch (CUDA path)
    for b in range(2):
        expect = brute_fps(pos[b].double().numpy(), 50)
        assert idx[b].tolist() == expect
        assert fps_numpy(pos[b].numpy(), 50).tolist() == expect        # fpsample (CPU path)
    assert len(set(idx[0].tolist())) == 50


@pytest.mark.parametrize("dense_pairs", [0, 1 << 19])   # the KD-tree path, all distances
def test_ball_query_matches_brute_force(dense_pairs, monkeypatch):
    monkeypatch.setattr(geometry, "DENSE_PAIRS", dense_pairs)
    g = torch.Generator().manual_seed(1)
    pos, r, k = torch.rand(2, 300, 3, generator=g), 0.15, 8
    centers = pos[:, :40]
    idx = ball_query(pairwise_sq_dist(centers, pos), r, k)
    assert idx.shape == (2, 40, k)
    for b in range(2):
        np.testing.assert_array_equal(ball_query_numpy(pos[b].numpy(), centers[b].numpy(), r, k), idx[b].numpy())
        for i in range(40):
            hits = [j for j in range(300) if ((pos[b, j] - centers[b, i]) ** 2).sum() < r * r][:k]
            expect = hits + [hits[0]] * (k - len(hits))
            assert idx[b, i].tolist() == expect
    assert (idx[..., 1] == idx[..., 0]).any()                          # some rows were padded


def test_three_nn_matches_brute_force():
    g = torch.Generator().manual_seed(2)
    fine, coarse = torch.rand(1, 64, 3, generator=g), torch.rand(1, 16, 3, generator=g)
    idx, w = three_nn_weights(pairwise_sq_dist(fine, coarse))
    d = torch.cdist(fine[0].double(), coarse[0].double())
    ref = d.argsort(-1)[:, :3]
    assert torch.equal(idx[0], ref)
    inv = 1 / (d.gather(1, ref) + 1e-8)
    torch.testing.assert_close(w[0].double(), inv / inv.sum(-1, keepdim=True), rtol=1e-5, atol=1e-6)
    idx_np, w_np = three_nn_numpy(fine[0].numpy(), coarse[0].numpy())
    np.testing.assert_array_equal(idx_np, ref.numpy())
    np.testing.assert_allclose(w_np, w[0].numpy(), rtol=1e-5, atol=1e-6)


def test_geometry_levels():
    pos = torch.rand(3, 256, 3) * 2 - 1
    geo = build_geometry(pos)
    assert [p.shape[1] for p in geo.pos] == [256, 128, 64, 32, 16]
    for k in range(4):
        assert geo.group[k].shape == (3, geo.pos[k + 1].shape[1], 32)
        assert geo.interp_idx[k].shape == (3, geo.pos[k].shape[1], 3)
        torch.testing.assert_close(geo.interp_w[k].sum(-1), torch.ones(3, geo.pos[k].shape[1]))
        assert int(geo.group[k].max()) < geo.pos[k].shape[1]
    torch.testing.assert_close(geo.pos[1][1], pos[1][geo.sample[0][1]])
    batched = _torch_geometry(pos, 0.05, 2.5, 32, 4, chunk=2)         # the CUDA path, chunked: same indices
    for f in Geometry.FIELDS:
        for a, b in zip(getattr(geo, f), getattr(batched, f)):
            torch.testing.assert_close(a, b)


def inputs(b=2, n=256, c=10, text_dim=384, seed=0):
    g = torch.Generator().manual_seed(seed)
    fts = torch.randn(b, n, c, generator=g)
    fts[..., :3] = torch.rand(b, n, 3, generator=g) * 2 - 1
    state = torch.tensor([[0.1, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]]).repeat(b, 1)
    txt_mask = torch.ones(b, 6, dtype=torch.bool)
    txt_mask[1, 4:] = False
    return (fts, torch.tensor([[0.2, 0.0, 1.0]]).repeat(b, 1), torch.full((b,), 0.8), torch.arange(b),
            state, torch.randn(b, 6, text_dim, generator=g), txt_mask)


def test_shapes_through_every_stage():
    torch.manual_seed(0)
    m = build_polarnet(width=8, num_layers=1).eval()
    args = inputs()
    fts = args[0]
    geo = m.geometry(fts)
    feats = m.encoder(fts, geo)
    assert [tuple(f.shape) for f in feats] == [(2, 256, 8), (2, 128, 16), (2, 64, 32), (2, 32, 64), (2, 16, 128)]
    ctx = m.fusion(feats[4], geo.pos[4], args[3], args[4], args[5], args[6])
    assert ctx.shape == (2, 16, 64)
    fused = torch.cat([feats[4], ctx], -1)
    f0 = m.decoder(feats[:4] + [fused], geo)
    assert f0.shape == (2, 256, 8)
    out = m(*args)
    assert out["pos"].shape == (2, 3) and out["quat"].shape == (2, 4) and out["open_logit"].shape == (2,)
    torch.testing.assert_close(out["quat"].norm(dim=-1), torch.ones(2))
    torch.testing.assert_close(out["heatmap"].sum(-1), torch.ones(2))
    out2 = m(*args, geometry=geo)                                      # precomputed == in-model geometry
    torch.testing.assert_close(out["pos"], out2["pos"])
    # the predicted position is the heatmap-weighted (point + offset), un-normalised to metres
    assert (out["pos"] - args[1]).norm(dim=-1).max() < 3 * 0.8


def test_eval_bn_folding_is_exact():
    torch.manual_seed(0)
    sa = SetAbstraction(8, 16, 0.2)
    for mod in sa.modules():
        if isinstance(mod, torch.nn.BatchNorm1d):
            mod.running_mean.uniform_(-1, 1)
            mod.running_var.uniform_(0.5, 2)
            mod.weight.data.uniform_(0.5, 2)
            mod.bias.data.uniform_(-1, 1)
    pos = torch.rand(2, 64, 3)
    geo = build_geometry(pos, radius=0.2, stages=1)
    f = torch.randn(2, 64, 8)
    args = (f, geo.pos[0], geo.pos[1], geo.sample[0], geo.group[0])
    sa.eval()
    folded = sa(*args)
    for mod in sa.modules():                                           # unfolded path, running stats
        if isinstance(mod, (SetAbstraction, LinearBN)):
            mod.training = True
    torch.testing.assert_close(sa(*args), folded, rtol=1e-5, atol=1e-5)


def test_euler_matches_scipy():
    q = Rotation.random(20, random_state=0).as_quat()                  # xyzw
    ours = quat_to_euler_xyz(torch.tensor(q, dtype=torch.float64))
    np.testing.assert_allclose(ours.numpy(), Rotation.from_quat(q).as_euler("xyz"), atol=1e-9)


@pytest.mark.parametrize("text_dim,expected", [(512, 14_150_537), (384, 14_085_001)])
def test_parameter_count(text_dim, expected):
    m = build_polarnet(width=64, num_layers=2, text_dim=text_dim, collision_head=False)  # the paper's heads
    assert sum(p.numel() for p in m.parameters() if p.requires_grad) == expected
    with_flag = build_polarnet(width=64, num_layers=2, text_dim=text_dim)  # + one output of the 768-wide MLP
    assert sum(p.numel() for p in with_flag.parameters() if p.requires_grad) == expected + 768 + 1
    assert sum(p.numel() for p in m.encoder.parameters()) == 2_102_144
    assert sum(p.numel() for p in m.decoder.parameters()) == 1_658_624
    assert sum(p.numel() for p in m.fusion.transformer.parameters()) == 8_408_064


def _reference_fp(fp, skip, coarse, idx, w):
    """Feature propagation as the textbook writes it: interpolate, concatenate, 2x conv + BN + ReLU."""
    up = (torch.stack([coarse[b][idx[b]] for b in range(len(idx))]) * w.unsqueeze(-1)).sum(2)
    return fp.mlp(torch.cat([skip, up], dim=-1))


@pytest.mark.parametrize("train_mode", [True, False])
def test_fused_stages_compute_the_reference_function(train_mode):
    """The fused SA tail and the projected FP compute what the plain layers compute: outputs, every
    parameter gradient and the BatchNorm running statistics (float64, so only rounding differs)."""
    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1).double()
    for mod in model.modules():                                        # signs of gamma both ways
        if isinstance(mod, torch.nn.BatchNorm1d):
            mod.weight.data.uniform_(-1.5, 1.5)
    reference = copy.deepcopy(model)
    for mod in reference.modules():
        if isinstance(mod, SetAbstraction):
            mod.fused = False
    for fp in reference.decoder.stages:
        fp.forward = functools.partial(_reference_fp, fp)
    args = [a.double() if a.is_floating_point() else a for a in inputs(b=3, n=128)]
    model.train(train_mode), reference.train(train_mode)
    torch.manual_seed(1)                                               # the same dropout masks
    out = model(*args)
    torch.manual_seed(1)
    ref = reference(*args)
    for key in ("pos", "quat", "open_logit", "heatmap"):
        torch.testing.assert_close(out[key], ref[key], rtol=1e-9, atol=1e-11)
    if not train_mode:
        return
    (out["pos"].sum() + out["quat"].square().sum() + out["open_logit"].sum()).backward()
    (ref["pos"].sum() + ref["quat"].square().sum() + ref["open_logit"].sum()).backward()
    for (name, p), q in zip(model.named_parameters(), reference.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-7, atol=1e-10, msg=name)
    for (name, b), c in zip(model.named_buffers(), reference.buffers()):
        torch.testing.assert_close(b, c, rtol=1e-9, atol=1e-12, msg=name)


def _fit_fixed_batch(precision_bf16: bool, steps: int = 40) -> list[float]:
    from polarnet_ms.training.config import TrainConfig
    from polarnet_ms.training.loss import polarnet_loss
    from polarnet_ms.training.optim import make_optimizer

    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1).train()
    opt = make_optimizer(model, TrainConfig(lr=2e-3))
    args = inputs(b=8, n=256)
    target = torch.cat([torch.rand(8, 3) * 0.4 + torch.tensor([0.0, -0.2, 0.8]),
                        torch.nn.functional.normalize(torch.randn(8, 4, generator=torch.Generator().manual_seed(3)),
                                                      dim=-1),
                        (torch.arange(8) % 2).float().unsqueeze(1), (torch.arange(8) // 2 % 2).float().unsqueeze(1)], 1)
    geo = model.geometry(args[0])
    losses = []
    for _ in range(steps):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision_bf16):
            out = model(*args, geometry=geo)
        loss, _ = polarnet_loss({k: v.float() for k, v in out.items()}, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_bf16_training_lowers_the_loss_as_float32_does():
    """A fixed batch, the same initialisation: bf16 autocast (the optimised CPU path) and float32 both fit
    it. Measured (1 thread): both fall from 5.2 to 0.028 (fp32) and 0.034 (bf16) in 40 steps; the bounds
    leave a margin of 3x or more."""
    torch.set_num_threads(1)
    fp32, bf16 = _fit_fixed_batch(False), _fit_fixed_batch(True)
    torch.set_num_threads(os.cpu_count() or 1)
    assert fp32[-1] < 0.05 * fp32[0] and bf16[-1] < 0.05 * bf16[0], (fp32[::10], bf16[::10])
    assert bf16[-1] < 2.0 * fp32[-1] + 0.05, (fp32[-1], bf16[-1])


def test_euler_round_trip_and_bins():
    """euler_xyz_to_quat inverts quat_to_euler_xyz (scipy's convention); a quaternion's bins' centres lie
    within half a bin of it on every axis."""
    from polarnet_ms.model.rotation import bin_centres_to_quat, euler_bins, euler_xyz_to_quat

    q = torch.tensor(Rotation.random(64, random_state=1).as_quat(), dtype=torch.float64)
    back = euler_xyz_to_quat(quat_to_euler_xyz(q))
    assert torch.allclose((back * q).sum(-1).abs(), torch.ones(64, dtype=torch.float64), atol=1e-9)
    np.testing.assert_allclose(euler_xyz_to_quat(torch.tensor([[0.3, -0.2, 1.1]])).numpy(),
                               Rotation.from_euler("xyz", [0.3, -0.2, 1.1]).as_quat()[None], atol=1e-6)
    centres = quat_to_euler_xyz(bin_centres_to_quat(euler_bins(q.float(), 72), 72))
    diff = torch.remainder(centres - quat_to_euler_xyz(q.float()) + np.pi, 2 * np.pi) - np.pi
    assert diff.abs().max() <= np.deg2rad(2.5) + 1e-4


def test_rotation_bins_head_learns_like_the_quaternion_head():
    """With Euler bins the head outputs (B, 3, 72) logits and a unit quaternion; a few steps of the
    loss on a fixed batch lower it."""
    from polarnet_ms.training.loss import polarnet_loss

    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1, rotation_bins=72).train()
    args = inputs(b=4, n=256)
    out = model(*args)
    assert out["rot_logits"].shape == (4, 3, 72) and torch.allclose(out["quat"].norm(dim=-1), torch.ones(4), atol=1e-5)
    target = torch.cat([torch.rand(4, 3), torch.nn.functional.normalize(torch.randn(4, 4), dim=-1),
                        torch.ones(4, 2)], 1)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(8):
        loss, parts = polarnet_loss(model(*args), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["rot"])
    assert losses[-1] < 0.8 * losses[0], losses


def test_local_rotation_head_reads_the_features_under_the_heatmap():
    """``rotation_local``: the rotation depends on the decoder features where the heatmap points, and the
    rotation loss does not move the heatmap (its weights are detached): the position head's weights get no
    gradient from the rotation alone."""
    torch.manual_seed(0)
    model = build_polarnet(width=8, num_layers=1, rotation_local=True).train()
    assert model.rotation.mlp[0].in_features == 24 * 8 + 8
    args = inputs(b=2, n=256)
    out = model(*args)
    out["quat"].sum().backward()
    assert model.position.out[1].weight.grad is None or not model.position.out[1].weight.grad.any()
    assert model.decoder.stages[0].mlp[1].linear.weight.grad.abs().sum() > 0   # f0's features get it
    model.eval()
    with torch.no_grad():
        base = model(*args)["quat"]
        model.rotation.mlp[0].weight[:, 24 * 8:] = 0                            # no local columns
        assert not torch.allclose(model(*args)["quat"], base)
