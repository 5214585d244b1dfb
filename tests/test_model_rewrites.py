"""The FLOP-saving rewrites of the model compute the reference layers' function.

- SA per-pair layers (``fused.sa_chain``): first conv -> BN -> ReLU -> conv -> BN -> ReLU -> conv -> BN
  -> max over K, the plain layers' matrix products block by block;
- cross-attention to the text tokens with the query and output projections moved onto the tokens.
The references are the plain layers (``SetAbstraction.fused = False``, ``Fusion.reassociate = False``,
the textbook feature propagation): float64 to rounding, float32 within its tolerance, bf16 within bf16's.
"""

import copy
import functools
from pathlib import Path

import pytest
import torch

from polarnet_ms.model import PolarNet, PolarNetConfig, build_polarnet, fused
from polarnet_ms.model.fusion import Fusion, reassociation_pays
from polarnet_ms.model.geometry import build_geometry
from polarnet_ms.model.pointnext import SetAbstraction

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"


def _inputs(b=3, n=128, c=10, text_dim=384, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    fts = torch.randn(b, n, c, generator=g)
    fts[..., :3] = torch.rand(b, n, 3, generator=g) * 2 - 1
    state = torch.tensor([[0.1, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]]).repeat(b, 1)
    txt_mask = torch.ones(b, 6, dtype=torch.bool)
    txt_mask[1, 4:] = False                                            # a padded instruction
    args = (fts, torch.tensor([[0.2, 0.0, 1.0]]).repeat(b, 1), torch.full((b,), 0.8), torch.arange(b),
            state, torch.randn(b, 6, text_dim, generator=g), txt_mask)
    return [a.to(dtype) if a.is_floating_point() else a for a in args]


def _reference_fp(fp, skip, coarse, idx, w):
    """Feature propagation as the textbook writes it: interpolate, concatenate, 2x conv + BN + ReLU."""
    up = (torch.stack([coarse[b][idx[b]] for b in range(len(idx))]) * w.unsqueeze(-1).to(coarse.dtype)).sum(2)
    return fp.mlp(torch.cat([skip, up], dim=-1))


def _reference(model):
    ref = copy.deepcopy(model)
    for mod in ref.modules():
        if isinstance(mod, SetAbstraction):
            mod.fused = False
        if isinstance(mod, Fusion):
            mod.reassociate = False
    for fp in ref.decoder.stages:
        fp.forward = functools.partial(_reference_fp, fp)
    return ref


def _no_dropout(model):
    """Dropout off (the reassociated attention draws its mask on the same weights, but not from the
    same random stream as nn.MultiheadAttention)."""
    for mod in model.modules():
        if isinstance(mod, torch.nn.Dropout):
            mod.p = 0.0
        if isinstance(mod, torch.nn.MultiheadAttention):
            mod.dropout = 0.0
    return model


def _randomise_norms(model, seed=0):
    g = torch.Generator().manual_seed(seed)
    for mod in model.modules():                                        # signs of gamma both ways
        if isinstance(mod, torch.nn.BatchNorm1d):
            mod.weight.data = (torch.rand(mod.weight.shape, generator=g) * 3 - 1.5).to(mod.weight.dtype)
            mod.running_mean.uniform_(-0.5, 0.5, generator=g)
            mod.running_var.uniform_(0.5, 2, generator=g)


def _loss(out):
    return (out["pos"].sum() + out["quat"].square().sum() + out["open_logit"].sum()
            + out["collision_logit"].sum() + (out["heatmap"] * torch.linspace(0, 1, out["heatmap"].shape[1],
                                                                               dtype=out["heatmap"].dtype)).sum())


def _compare(model, ref, args, rtol, atol, grad_rtol, grad_atol, train=True):
    model.train(train), ref.train(train)
    with torch.set_grad_enabled(train):                                # eval: inference, as the policy runs
        out, expect = model(*args), ref(*args)
    for key in ("pos", "quat", "open_logit", "collision_logit", "heatmap"):
        torch.testing.assert_close(out[key], expect[key], rtol=rtol, atol=atol, msg=key)
    if not train:
        return
    _loss(out).backward()
    _loss(expect).backward()
    for (name, p), q in zip(model.named_parameters(), ref.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=grad_rtol, atol=grad_atol, msg=name)
    for (name, b), c in zip(model.named_buffers(), ref.buffers()):
        torch.testing.assert_close(b, c, rtol=rtol, atol=atol, msg=name)


@pytest.mark.parametrize("train", [True, False])
def test_rewritten_model_computes_the_reference_function_float64(train, monkeypatch):
    """Every rewrite at once against the plain layers, float64: outputs, every gradient, the BatchNorm
    running statistics. Blocks of a few centres, so every stage runs several blocks and a partial last one."""
    monkeypatch.setattr(fused, "BLOCK_BYTES", 3 * 32 * 16 * 8 + 8)      # 3 centres of stage 1's (32 x 16) y', float64
    torch.manual_seed(0)
    model = _no_dropout(build_polarnet(width=8, num_layers=2).double())
    _randomise_norms(model)
    ref = _reference(model)
    _compare(model, ref, _inputs(), 1e-9, 1e-11, 1e-7, 1e-10, train)


def test_rewritten_model_within_float32_tolerance():
    """The same comparison in float32 (the precision CPUs without native bf16 train in), default blocks,
    each path against the float64 truth: the rewritten model is at least as close to it as the plain
    layers are (2x + a float32 margin), outputs and every parameter's gradient. (Maxes over neighbours
    and BatchNorms amplify rounding: the plain layers' float32 gradients are ~1e-3 from float64 here,
    the rewritten model's ~1e-5.)"""
    torch.manual_seed(0)
    model = _no_dropout(build_polarnet(width=16, num_layers=2))
    _randomise_norms(model)
    ref = _reference(model)
    exact = _reference(model).double()
    args = _inputs(b=4, n=256, dtype=torch.float32)
    model.train(), ref.train(), exact.train()
    out, expect = model(*args), ref(*args)
    truth = exact(*[a.double() if a.is_floating_point() else a for a in args])
    for key in ("pos", "quat", "open_logit", "collision_logit", "heatmap"):
        scale = truth[key].abs().max().item()
        err = (out[key].double() - truth[key]).abs().max().item() / scale
        ref_err = (expect[key].double() - truth[key]).abs().max().item() / scale
        assert err <= 2 * ref_err + 1e-5, (key, err, ref_err)
        torch.testing.assert_close(out[key], expect[key], rtol=1e-3, atol=1e-4 * scale, msg=key)
    _loss(out).backward()
    _loss(expect).backward()
    _loss(truth).backward()
    for (name, p), q, e in zip(model.named_parameters(), ref.parameters(), exact.parameters()):
        scale = e.grad.norm().item() + 1e-12
        err, ref_err = (p.grad - e.grad).norm().item() / scale, (q.grad - e.grad).norm().item() / scale
        assert err <= 2 * ref_err + 1e-4, (name, err, ref_err)
        torch.testing.assert_close(p.grad, q.grad, rtol=5e-2, atol=5e-2 * e.grad.abs().max().item() + 1e-6, msg=name)


def test_duplicate_neighbours_share_the_max_as_amax_does():
    """Padded ball-query rows repeat their first hit: the repeated y' rows tie at the max, and the tail's
    gradient is shared among them as amax's backward shares it (float64, to rounding)."""
    torch.manual_seed(0)
    sa = SetAbstraction(8, 16, 0.05).double()                           # a small radius: most rows padded
    _randomise_norms(sa)
    pos = (torch.rand(2, 64, 3) * 2 - 1).double()
    geo = build_geometry(pos.float(), radius=0.05, stages=1)
    assert (geo.group[0][..., 1] == geo.group[0][..., 0]).float().mean() > 0.5
    f = torch.randn(2, 64, 8, dtype=torch.float64, requires_grad=True)
    args = (geo.pos[0].double(), geo.pos[1].double(), geo.sample[0], geo.group[0])
    ref = copy.deepcopy(sa)
    ref.fused = False
    weight = torch.randn(2, 32, 16, dtype=torch.float64)
    (sa(f, *args) * weight).sum().backward()
    grad_f, f.grad = f.grad, None
    (ref(f, *args) * weight).sum().backward()
    torch.testing.assert_close(grad_f, f.grad, rtol=1e-9, atol=1e-12)
    for (name, p), q in zip(sa.named_parameters(), ref.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-9, atol=1e-12, msg=name)


def test_distinct_pairs_drop_only_the_copies_of_a_centres_first_hit():
    group = torch.tensor([[4, 7, 9, 4],      # a padded slot
                          [2, 2, 2, 2],      # one hit
                          [1, 3, 5, 6],      # full
                          [8, 8, 3, 8]])     # copies of the first hit before another hit
    pairs = fused.distinct_pairs(group)
    assert pairs.runs == ((1, 1), (2, 1), (3, 1), (4, 1)) and pairs.k == 4
    assert pairs.order.tolist() == [1, 3, 0, 2] and pairs.inverse.tolist() == [2, 0, 3, 1]
    assert pairs.rows.tolist() == [2, 8, 3, 4, 7, 9, 1, 3, 5, 6]
    assert pairs.centre.tolist() == [1, 3, 3, 0, 0, 0, 2, 2, 2, 2]
    assert [b[:4] for b in pairs.blocks(16, torch.float32)] == [(0, 1, 0, 1), (1, 3, 1, 2), (3, 6, 2, 3), (6, 10, 3, 4)]
    full = fused.distinct_pairs(group[2:3])
    assert full.inverse is None and full.runs == ((4, 1),) and full.rows.tolist() == [1, 3, 5, 6]


def test_padded_clouds_run_fewer_pair_rows():
    """A small radius leaves most balls short of K points: the chain runs over far fewer than R * K rows."""
    geo = build_geometry(torch.rand(2, 64, 3) * 2 - 1, radius=0.05, stages=1)
    b, m, k = geo.group[0].shape
    pairs = fused.distinct_pairs((geo.group[0] + torch.arange(b).view(b, 1, 1) * 64).reshape(b * m, k))
    assert len(pairs.rows) < 0.5 * b * m * k and sum(c * n for c, n in pairs.runs) == len(pairs.rows)


def _sa_inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    pos = torch.rand(4, 512, 3, generator=g) * 2 - 1
    geo = build_geometry(pos, radius=0.3, stages=1)
    return torch.randn(4, 512, 32, generator=g), (geo.pos[0], geo.pos[1], geo.sample[0], geo.group[0])


def test_sa_op_backward_once_only():
    sa = SetAbstraction(32, 64, 0.3)
    f, args = _sa_inputs()
    out = sa(f.requires_grad_(), *args)
    out.sum().backward(retain_graph=True)
    with pytest.raises(RuntimeError, match="twice"):
        out.sum().backward()


def test_sa_op_in_bf16_autocast_is_as_close_to_float32_as_the_plain_layers():
    """Under bf16 autocast (CPUs with native bf16) the products run in bf16 and the statistics in float32.
    bf16's rounding moves some maxes to another neighbour, so gradients move by several % whichever way
    the block is computed: the op is held to the plain layers' own bf16 error."""
    torch.manual_seed(0)
    sa = SetAbstraction(32, 64, 0.3)
    _randomise_norms(sa)
    f0, args = _sa_inputs()
    g = torch.randn(4, 256, 64, generator=torch.Generator().manual_seed(1))
    res = {}
    for fused_op in (True, False):
        for bf16 in (False, True):
            sa.fused = fused_op
            sa.zero_grad()
            f = f0.clone().requires_grad_()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                out = sa(f, *args)
            (out.float() * g).sum().backward()
            res[fused_op, bf16] = [out.float().detach(), f.grad.float()] + [p.grad.clone() for p in sa.parameters()]
    for a, b, c in zip(res[True, True], res[False, True], res[False, False]):
        err, plain_err = ((a - c).norm() / c.norm()).item(), ((b - c).norm() / c.norm()).item()
        assert err <= 1.25 * plain_err + 0.005, (err, plain_err)


def test_cross_attention_reassociation_pays_only_for_few_tokens():
    assert reassociation_pays(128, 9, 512, 8) and reassociation_pays(128, 40, 512, 8)
    assert not reassociation_pays(128, 77, 512, 8)                       # CLIP's longest instructions


def test_cross_attention_with_many_tokens_takes_the_plain_path():
    """L * heads >= d: the layer's own forward (and the same function either way)."""
    torch.manual_seed(0)
    fusion = _no_dropout(Fusion(32, 16, 12, 1, nhead=4)).double().train()
    args = (torch.randn(2, 8, 32), torch.randn(2, 8, 3), torch.arange(2),
            torch.tensor([[0.1, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]] * 2), torch.randn(2, 5, 12),
            torch.ones(2, 5, dtype=torch.bool))
    args = [a.double() if a.is_floating_point() else a for a in args]
    ref = copy.deepcopy(fusion)
    ref.reassociate = False
    torch.testing.assert_close(fusion(*args), ref(*args), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["open_drawer.pt", "multitask3.pt", "turn_tap_probe.pt"])
def test_shipped_checkpoints_give_the_reference_outputs(name):
    """The rewrites keep every parameter's name and shape: the exported checkpoints load unchanged, and
    in eval mode (folded BatchNorm, as the policy runs) give the plain layers' outputs."""
    from polarnet_ms.checkpoint import load_checkpoint

    ck = load_checkpoint(SHIPPED / name)
    model = PolarNet(PolarNetConfig.from_dict(ck["model_config"]))
    model.load_state_dict(ck["model"])
    model.eval()
    ref = _reference(model).eval()
    args = _inputs(b=2, n=2048, text_dim=model.cfg.text_dim, dtype=torch.float32)
    with torch.inference_mode():
        out, expect = model(*args), ref(*args)
    for key in ("pos", "quat", "open_logit"):
        torch.testing.assert_close(out[key], expect[key], rtol=1e-4, atol=2e-5, msg=key)


def test_auto_precision_is_bf16_only_where_the_cpu_has_it_natively(monkeypatch):
    """``--precision auto`` on a CPU: bf16 with AMX-BF16 or AVX512-BF16 (or Arm's BF16), float32 with AVX2
    or plain AVX512 (where bf16 is emulated); the reason names the flags either way."""
    from polarnet_ms import precision

    cases = {("avx2", "fma"): False, ("avx512f", "avx512bw", "avx512vl"): False,
             ("avx512f", "avx512_bf16"): True, ("avx512f", "amx_tile", "amx_bf16"): True, ("asimd", "bf16"): True}
    for flags, native in cases.items():
        monkeypatch.setattr(precision, "cpu_flags", lambda flags=flags: frozenset(flags))
        choice = precision.choose("auto", torch.device("cpu"))
        assert choice.bf16 is native and choice.reason.startswith("auto: "), (flags, choice)
        assert ("emulated" not in choice.reason) is native
        assert any(f in choice.reason for f in flags), choice
        assert precision.choose("fp32", torch.device("cpu")).bf16 is False
        forced = precision.choose("bf16", torch.device("cpu"))
        assert forced.bf16 and (("emulated" in forced.reason) is not native)
    monkeypatch.setattr(precision, "cpu_flags", lambda: None)
    assert not precision.choose("auto", torch.device("cpu")).bf16
    with pytest.raises(ValueError):
        precision.choose("fp16", torch.device("cpu"))
