"""PointNeXt-S encoder/decoder as PolarNet uses it (reference §2.1, §2.4), in plain vectorised torch.

Geometry (farthest point sampling, ball query, 3-NN interpolation weights) depends only on point
positions, so it is computed by ``build_geometry`` -- either inside the model's forward, or ahead of
time in the data loader's workers (``polarnet_ms.train``) and handed in. Both paths run the same code.

All positions here are in the normalised frame (gripper-centred, unit ball); B = batch of point clouds,
N_k = points at level k (N_0 = input points, N_k = N_0 / 2**k), C = feature channels, K = nsample.
Features are channels-last, (B, N, C); a 1x1 convolution is an nn.Linear on the last dim.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, D), idx (B, *S) long -> (B, *S, D): x[b, idx[b, ...]] (one index_select of rows)."""
    b, n, d = x.shape
    offset = (torch.arange(b, device=idx.device) * n).view(b, *([1] * (idx.dim() - 1)))
    return x.reshape(b * n, d).index_select(0, (idx + offset).reshape(-1)).reshape(*idx.shape, d)


def bn_affine(norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as y = x * scale + shift, (C,) each, so it folds into the preceding linear."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    return scale, norm.bias - norm.running_mean * scale


def pairwise_sq_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a (B, M, 3), b (B, N, 3) -> (B, M, N) squared Euclidean distances, exact (no |a|^2 - 2ab + |b|^2)."""
    d = torch.zeros(a.shape[0], a.shape[1], b.shape[1], dtype=a.dtype, device=a.device)
    for c in range(3):
        d.add_((a[..., c].unsqueeze(2) - b[..., c].unsqueeze(1)).square_())
    return d


def farthest_point_sample(d2: torch.Tensor, m: int) -> torch.Tensor:
    """d2 (B, N, N) squared distances of a cloud to itself -> (B, m) long indices. Starts at index 0
    (points are pre-shuffled), then picks the point farthest from the chosen set; ties go to the lowest
    index (argmax), as the CUDA kernel. The sequential loop runs in numpy over rows of d2: ~3 us a
    pick on CPU, against ~25 us for the same loop in torch, whose per-op overhead dominates."""
    d = d2.detach().cpu().numpy()
    bsz, n, _ = d.shape
    idx = np.zeros((bsz, m), dtype=np.int64)
    for b in range(bsz):
        nearest = np.full(n, np.inf, dtype=d.dtype)                     # (N,) sq. dist to chosen set
        far = 0
        for i in range(m):
            idx[b, i] = far
            np.minimum(nearest, d[b, far], out=nearest)
            far = nearest.argmax()
    return torch.from_numpy(idx).to(d2.device)


def ball_query(d2: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """d2 (B, M, N) squared distances centres -> points  ->  (B, M, k) long: the first k points (in index
    order) with d2 < radius**2; rows with fewer are padded with their first hit (PointNet++ kernel).
    Every centre is one of the points, so each row has at least one hit."""
    n = d2.shape[-1]
    order = torch.arange(n, dtype=d2.dtype, device=d2.device)
    key = (d2 >= radius * radius).to(d2.dtype).mul_(n).add_(order)     # misses sort after all hits
    idx = key.topk(min(k, n), dim=-1, largest=False, sorted=True).values.long()  # (B, M, k) ascending
    return torch.where(idx >= n, idx[..., :1], idx)


def three_nn_weights(d2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """d2 (B, N, M) squared distances fine -> coarse  ->  idx (B, N, 3) long, w (B, N, 3): the 3 nearest
    coarse points and inverse-distance weights 1/(d + 1e-8) normalised to sum 1 (d Euclidean)."""
    d2_3, idx = d2.topk(3, dim=-1, largest=False)
    w = 1.0 / (d2_3.sqrt() + 1e-8)
    return idx, w / w.sum(-1, keepdim=True)


@dataclass
class Geometry:
    """Index tensors for one batch; lists run over the 4 stages k = 1..4 (coarsening)."""
    pos: list[torch.Tensor]         # level 0..4 positions, (B, N_k, 3)
    sample: list[torch.Tensor]      # stage k: (B, N_k) FPS indices into level k-1
    group: list[torch.Tensor]       # stage k: (B, N_k, K) indices into level k-1
    interp_idx: list[torch.Tensor]  # stage k: (B, N_{k-1}, 3) indices into level k
    interp_w: list[torch.Tensor]    # stage k: (B, N_{k-1}, 3) interpolation weights

    FIELDS = ("pos", "sample", "group", "interp_idx", "interp_w")

    def to(self, device) -> "Geometry":
        return Geometry(*[[t.to(device) for t in getattr(self, f)] for f in Geometry.FIELDS])

    @staticmethod
    def cat(parts: list["Geometry"]) -> "Geometry":
        return Geometry(*[[torch.cat(ts) for ts in zip(*[getattr(g, f) for g in parts])]
                          for f in Geometry.FIELDS])


@torch.no_grad()
def build_geometry(pos: torch.Tensor, radius: float = 0.05, radius_scaling: float = 2.5,
                   nsample: int = 32, stages: int = 4, chunk: int = 16) -> Geometry:
    """pos (B, N, 3) normalised positions -> Geometry. Radii r_k = radius * radius_scaling**(k-1).
    Runs ``chunk`` clouds at a time so the (N, N) distance matrices stay small."""
    if pos.shape[0] > chunk:
        return Geometry.cat([build_geometry(p, radius, radius_scaling, nsample, stages, chunk)
                             for p in pos.split(chunk)])
    levels, sample, group, interp_idx, interp_w = [pos], [], [], [], []
    for k in range(stages):
        p = levels[-1]                                                      # (B, N, 3)
        d2 = pairwise_sq_dist(p, p)                                         # (B, N, N), reused below
        s = farthest_point_sample(d2, p.shape[1] // 2)                      # (B, M)
        sample.append(s)
        levels.append(gather_points(p, s))                                  # (B, M, 3)
        rows = gather_points(d2, s)                                         # (B, M, N) centres -> points
        group.append(ball_query(rows, radius * radius_scaling ** k, nsample))
        i, w = three_nn_weights(rows.transpose(1, 2))                       # (B, N, M) points -> centres
        interp_idx.append(i)
        interp_w.append(w)
    return Geometry(levels, sample, group, interp_idx, interp_w)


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
        return torch.relu_(y) if self.relu else y


class SetAbstraction(nn.Module):
    """Stride-2 residual SA block: group (dp/r, f_j) -> 3x [1x1 conv + BN] (ReLU on the first two)
    -> max over neighbours; plus a biased 1x1 conv of f at the centres; ReLU of the sum.

    The first conv is linear in [dp, f_j], so W [dp; f_j] = W_dp dp + W_f f_j: W_f is applied once per
    point before grouping instead of once per (centre, neighbour) pair (K/2 = 16x fewer multiply-adds)."""

    def __init__(self, c_in: int, c_out: int, radius: float):
        super().__init__()
        self.radius = radius
        mid = c_out // 2
        self.first_dp = nn.Linear(3, mid, bias=False)
        self.first_f = nn.Linear(c_in, mid, bias=False)
        self.first_norm = nn.BatchNorm1d(mid)
        self.mlp = nn.Sequential(LinearBN(mid, mid, relu=True), LinearBN(mid, c_out, relu=False))
        self.identity = nn.Linear(c_in, c_out, bias=True)

    def forward(self, f, pos, new_pos, sample, group):
        # f (B, N, C_in), pos (B, N, 3), new_pos (B, M, 3), sample (B, M), group (B, M, K) -> (B, M, C_out)
        dp = (gather_points(pos, group) - new_pos.unsqueeze(2)) / self.radius  # (B, M, K, 3)
        if self.training:
            h = gather_points(self.first_f(f), group) + self.first_dp(dp)   # (B, M, K, mid)
            h = self.first_norm(h.reshape(-1, h.shape[-1])).reshape(h.shape)
        else:
            scale, shift = bn_affine(self.first_norm)
            h = gather_points(F.linear(f, self.first_f.weight * scale.unsqueeze(1), shift), group) \
                + F.linear(dp, self.first_dp.weight * scale.unsqueeze(1))
        h = torch.relu_(h)
        x = self.mlp(h).amax(dim=2)                                         # (B, M, C_out)
        return torch.relu_(x + self.identity(gather_points(f, sample)))


class FeaturePropagation(nn.Module):
    """3-NN inverse-distance interpolation from level k to level k-1, concat [skip, interpolated],
    2x [1x1 conv (no bias) + BN + ReLU]."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.mlp = nn.Sequential(LinearBN(c_in, c_out, relu=True), LinearBN(c_out, c_out, relu=True))

    def forward(self, skip, coarse, idx, w):
        # skip (B, N, C_s), coarse (B, M, C_c), idx/w (B, N, 3) -> (B, N, C_out)
        up = (gather_points(coarse, idx) * w.unsqueeze(-1)).sum(2)          # (B, N, C_c)
        return self.mlp(torch.cat([skip, up], dim=-1))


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
