"""PointNeXt-S encoder/decoder as PolarNet uses it (PolarNet's PointNeXt-S c64 U-Net; PointNeXt, NeurIPS 2022),
in plain vectorised torch.

The sampling and grouping indices come from ``geometry.build_geometry`` (inside the model's forward,
or ahead of time in the data loader's workers) as a ``Geometry``.

All positions here are in the normalised frame (gripper-centred, unit ball); B = batch of point clouds,
N_k = points at level k (N_0 = input points, N_k = N_0 / 2**k), C = feature channels, K = nsample.
Features are channels-last, (B, N, C); a 1x1 convolution is an nn.Linear on the last dim.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .fused import bn_affine, distinct_pairs, sa_chain, sa_chain_eval
from .geometry import Geometry


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, D), idx (B, *S) long -> (B, *S, D): x[b, idx[b, ...]] (one index_select of rows)."""
    b, n, d = x.shape
    offset = (torch.arange(b, device=idx.device) * n).view(b, *([1] * (idx.dim() - 1)))
    return x.reshape(b * n, d).index_select(0, (idx + offset).reshape(-1)).reshape(*idx.shape, d)


class LinearBN(nn.Module):
    """Linear (no bias) + BatchNorm over the last dim of (..., C) + optional ReLU: a 1x1 Conv + BN in
    channels-last layout, which runs ~1.4x faster than Conv2d on CPU."""

    def __init__(self, c_in: int, c_out: int, relu: bool):
        super().__init__()
        self.linear = nn.Linear(c_in, c_out, bias=False)
        self.norm = nn.BatchNorm1d(c_out)
        self.relu = relu

    def forward(self, x):
        if self.training:  # batch statistics
            y = self.norm(self.linear(x).reshape(-1, self.norm.num_features)).reshape(*x.shape[:-1], -1)
        else:              # running statistics folded into the weights: one addmm
            scale, shift = bn_affine(self.norm)
            y = F.linear(x, self.linear.weight * scale.unsqueeze(1), shift)
        return torch.relu_(y) if self.relu else y                      # y is fresh; neither op saves it


class SetAbstraction(nn.Module):
    """Stride-2 residual SA block: group (dp/r, f_j) -> 3x [1x1 conv + BN] (ReLU on the first two)
    -> max over neighbours; plus a biased 1x1 conv of f at the centres; ReLU of the sum.

    The first conv is linear in [dp, f_j], so W [dp; f_j] = W_dp dp + W_f f_j: W_f is applied once per
    point before grouping instead of once per (centre, neighbour) pair (K/2 = 16x fewer multiply-adds).
    W_dp stays per pair: moving it too (W_dp p_j / r - W_dp c / r) would save 0.2 % of a step's FLOPs
    but subtract two products of up to |p| / r = 20 (first stage), so that h carries 10-20x float32's
    rounding of the per-pair form (measured: the model's gradients 2 % from float64 instead of 0.1 %).
    The per-pair layers run once per distinct (centre, neighbour) pair (``fused.Pairs``: a padded slot
    repeats its centre's first hit, and is counted where the reference counts it), as one op block by
    block, the per-pair tensors kept in cache: in training ``fused.sa_chain`` (batch statistics, the
    same matrix products), in inference (eval, no grad) ``fused.sa_chain_eval`` with each BatchNorm folded
    into its Linear. ``fused = False``, or eval with grad on, runs the plain layers (the tail as Linear ->
    BatchNorm -> max): the reference the tests and the benchmark compare with."""

    fused = True

    def __init__(self, c_in: int, c_out: int, radius: float):
        super().__init__()
        self.radius = radius
        mid = c_out // 2
        self.first_dp = nn.Linear(3, mid, bias=False)
        self.first_f = nn.Linear(c_in, mid, bias=False)
        self.first_norm = nn.BatchNorm1d(mid)
        self.mlp = nn.Sequential(LinearBN(mid, mid, relu=True), LinearBN(mid, c_out, relu=False))
        self.identity = nn.Linear(c_in, c_out, bias=True)

    def _distinct_pairs(self, pos, new_pos, group):
        """-> the query's distinct pairs (``fused.Pairs``, rows of the flattened batch), their dp/r (U, 3)."""
        b, m, k = group.shape
        pairs = distinct_pairs((group + (torch.arange(b, device=group.device) * pos.shape[1]).view(b, 1, 1))
                               .reshape(b * m, k))
        dp = pos.reshape(-1, 3).index_select(0, pairs.rows) - new_pos.reshape(-1, 3).index_select(0, pairs.centre)
        return pairs, dp / self.radius

    def forward(self, f, pos, new_pos, sample, group):
        # f (B, N, C_in), pos (B, N, 3), new_pos (B, M, 3), sample (B, M), group (B, M, K) -> (B, M, C_out)
        b, m, k = group.shape
        norms = (self.first_norm, self.mlp[0].norm, self.mlp[1].norm)
        if self.fused and self.training and all(n.training for n in norms):
            pairs, dp = self._distinct_pairs(pos, new_pos, group)
            pf = self.first_f(f)                                            # (B, N, mid)
            x = sa_chain(pf.reshape(-1, pf.shape[-1]), dp, pairs, self.first_dp, self.first_norm,
                         self.mlp[0], self.mlp[1])
            return torch.relu_(x.reshape(b, m, -1) + self.identity(gather_points(f, sample)))
        if self.fused and not self.training and not any(n.training for n in norms) and not torch.is_grad_enabled():
            pairs, dp = self._distinct_pairs(pos, new_pos, group)           # inference: BatchNorms folded in
            (s1, t1), (s0, t0), (st, tt) = (bn_affine(n) for n in norms)
            pf = F.linear(f, self.first_f.weight * s1.unsqueeze(1), t1)    # (B, N, mid)
            x = sa_chain_eval(pf.reshape(-1, pf.shape[-1]), dp, pairs, self.first_dp.weight * s1.unsqueeze(1),
                              self.mlp[0].linear.weight * s0.unsqueeze(1), t0,
                              self.mlp[1].linear.weight * st.unsqueeze(1), tt)
            return torch.relu_(x.reshape(b, m, -1) + self.identity(gather_points(f, sample)))
        dp = (gather_points(pos, group) - new_pos.unsqueeze(2)) / self.radius  # (B, M, K, 3)
        if self.training:
            h = gather_points(self.first_f(f), group) + self.first_dp(dp)   # (B, M, K, mid)
            h = self.first_norm(h.reshape(-1, h.shape[-1])).reshape(h.shape)
        else:
            scale, shift = bn_affine(self.first_norm)
            h = gather_points(F.linear(f, self.first_f.weight * scale.unsqueeze(1), shift), group) \
                .add_(F.linear(dp, self.first_dp.weight * scale.unsqueeze(1)))  # in place on the gather's output
        h = self.mlp[0](torch.relu(h) if self.training else torch.relu_(h))  # (B, M, K, mid)
        x = self.mlp[1](h).amax(dim=2)                                      # (B, M, C_out) max over K
        return torch.relu_(x + self.identity(gather_points(f, sample)))


class FeaturePropagation(nn.Module):
    """3-NN inverse-distance interpolation from level k to level k-1, concat [skip, interpolated],
    2x [1x1 conv (no bias) + BN + ReLU].

    Computed without the concatenation: the first conv is linear in [skip, up] and the interpolation
    is linear in the coarse features, so W [skip; interp(coarse)] = W_s skip + interp(W_c coarse): the
    coarse features are projected at the coarse level (half the points, C_out <= C_c channels) and
    interpolated after. Same parameters, same function."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.mlp = nn.Sequential(LinearBN(c_in, c_out, relu=True), LinearBN(c_out, c_out, relu=True))

    def forward(self, skip, coarse, idx, w):
        # skip (B, N, C_s), coarse (B, M, C_c), idx/w (B, N, 3) -> (B, N, C_out)
        first = self.mlp[0]
        weight = first.linear.weight                                        # (C_out, C_s + C_c)
        shift = None
        if not self.training:                                               # running statistics folded in
            scale, shift = bn_affine(first.norm)
            weight = weight * scale.unsqueeze(1)
        c_s = skip.shape[-1]
        coarse_proj = F.linear(coarse, weight[:, c_s:])                      # (B, M, C_out)
        up = (gather_points(coarse_proj, idx) * w.unsqueeze(-1).to(coarse_proj.dtype)).sum(2)  # (B, N, C_out)
        y = F.linear(skip, weight[:, :c_s], shift) + up
        if self.training:
            y = first.norm(y.reshape(-1, y.shape[-1])).reshape(y.shape)
        return self.mlp[1](torch.relu(y))


class PointNextEncoder(nn.Module):
    """Stem Conv1d (linear) + 4 residual SA stages; channels [w, 2w, 4w, 8w, 16w]."""

    def __init__(self, in_channels: int, width: int = 64, radius: float = 0.05, radius_scaling: float = 2.5):
        super().__init__()
        self.channels = [width * 2 ** k for k in range(5)]
        self.stem = nn.Linear(in_channels, width, bias=True)  # linear: no norm, no activation
        self.stages = nn.ModuleList(
            SetAbstraction(self.channels[k], self.channels[k + 1], radius * radius_scaling ** k) for k in range(4))

    def forward(self, fts: torch.Tensor, geo: Geometry) -> list[torch.Tensor]:
        # fts (B, N_0, C_in) -> features per level [(B, N_0, w), (B, N_1, 2w), ..., (B, N_4, 16w)]
        feats = [self.stem(fts)]
        for k, sa in enumerate(self.stages):
            feats.append(sa(feats[-1], geo.pos[k], geo.pos[k + 1], geo.sample[k], geo.group[k]))
        return feats


class PointNextDecoder(nn.Module):
    """4 FP stages, coarse to fine; ``channels`` are the encoder's with the fused top level
    (PolarNet: [w, 2w, 4w, 8w, 16w + 8w]). Output (B, N_0, w)."""

    def __init__(self, channels: list[int]):
        super().__init__()
        # stage k (k = 4..1) lifts level k (channels[k]) onto level k-1 (skip channels[k-1]) -> channels[k-1]
        self.stages = nn.ModuleList(FeaturePropagation(channels[k - 1] + channels[k], channels[k - 1])
                                    for k in range(1, 5))

    def forward(self, feats: list[torch.Tensor], geo: Geometry) -> torch.Tensor:
        # feats: levels 0..4, (B, N_k, channels[k]), feats[4] the fused top level -> (B, N_0, w)
        x = feats[4]
        for k in range(4, 0, -1):
            x = self.stages[k - 1](feats[k - 1], x, geo.interp_idx[k - 1], geo.interp_w[k - 1])
        return x
