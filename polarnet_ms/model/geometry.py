"""PointNeXt's sampling and grouping indices: farthest point sampling, ball query, 3-NN weights.

They depend only on point positions, so the data loader may compute them ahead of the model
(``polarnet_ms.train`` does, in its workers). Two implementations of one function:
- CPU (numpy arrays of one cloud at a time): ``fpsample``'s C++ farthest point sampling and
  SciPy's KD-tree for the ball query and the 3 nearest neighbours, ~10 ms for a 2048-point cloud;
- any torch device (CUDA): batched loops that keep only the (B, N) running distances for FPS and
  (B, M, N) distance blocks for the neighbour searches.
Both follow PointNet++'s CUDA kernels (tests compare them with brute force and with each other):
- FPS starts at index 0 (points are pre-shuffled) and takes the point farthest from the chosen
  set, ties to the lowest index;
- the ball query keeps the first ``k`` points in index order with squared distance < r^2, rows
  with fewer padded with their first hit (a centre is one of the points, so it has one);
- 3-NN weights are 1 / (d + 1e-8) over the three nearest coarse points, normalised to sum 1.

Positions are in the normalised frame (gripper-centred, unit ball). B = clouds, N_k = points at
level k (N_k = N_0 / 2**k), K = neighbours per centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import fpsample
import numpy as np
import torch
from scipy.spatial import cKDTree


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
        return Geometry(*[[t.to(device, non_blocking=True) for t in getattr(self, f)] for f in Geometry.FIELDS])

    @staticmethod
    def cat(parts: list["Geometry"]) -> "Geometry":
        return Geometry(*[[torch.cat(ts) for ts in zip(*[getattr(g, f) for g in parts])]
                          for f in Geometry.FIELDS])


# ------------------------------------------------------------------------------------------ numpy (CPU)

def fps_numpy(p: np.ndarray, m: int) -> np.ndarray:
    """p (N, 3) -> (m,) int64 farthest point sample starting at index 0 (distances in float32)."""
    return fpsample.fps_sampling(np.ascontiguousarray(p, dtype=np.float32), m, start_idx=0).astype(np.int64)


DENSE_PAIRS = 1 << 19   # up to this many (centre, point) pairs the ball query takes all distances (~3x faster)


def ball_query_numpy(points: np.ndarray, centres: np.ndarray, radius: float, k: int) -> np.ndarray:
    """points (N, 3), centres (M, 3) -> (M, k) int64: the first k points in index order inside the ball.
    Squared distances in the input dtype, as the brute-force rule: all M x N of them for small levels, a
    KD-tree's candidate pairs for the first (where few points fall in each ball)."""
    if len(centres) * len(points) <= DENSE_PAIRS:
        d2 = (centres[:, None, 0] - points[None, :, 0]) ** 2
        d2 += (centres[:, None, 1] - points[None, :, 1]) ** 2
        d2 += (centres[:, None, 2] - points[None, :, 2]) ** 2
        i, j = np.nonzero(d2 < radius * radius)                          # row-major: by centre, then point
    else:
        pairs = cKDTree(centres).sparse_distance_matrix(cKDTree(points), radius, output_type="ndarray")
        d2 = ((points[pairs["j"]] - centres[pairs["i"]]) ** 2).sum(1)
        pairs = pairs[d2 < radius * radius]
        order = np.lexsort((pairs["j"], pairs["i"]))                     # by centre, then point index
        i, j = pairs["i"][order], pairs["j"][order]
    starts = np.searchsorted(i, np.arange(len(centres)))
    rank = np.arange(len(i)) - starts[i]                             # position of the hit in its row
    keep = rank < k
    out = np.full((len(centres), k), -1, dtype=np.int64)
    out[i[keep], rank[keep]] = j[keep]
    first = out[:, :1]
    return np.where(out < 0, first, out)


def three_nn_numpy(fine: np.ndarray, coarse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """fine (N, 3), coarse (M, 3) -> idx (N, 3) int64, inverse-distance weights (N, 3) float32."""
    d, idx = cKDTree(coarse).query(fine, k=3)
    w = 1.0 / (d.astype(fine.dtype) + 1e-8)
    return idx.astype(np.int64), w / w.sum(-1, keepdims=True)


def _cloud_geometry(p: np.ndarray, radius: float, radius_scaling: float, nsample: int, stages: int):
    levels, sample, group, interp_idx, interp_w = [p], [], [], [], []
    for k in range(stages):
        s = fps_numpy(levels[-1], levels[-1].shape[0] // 2)
        sample.append(s)
        levels.append(levels[-1][s])
        group.append(ball_query_numpy(levels[-2], levels[-1], radius * radius_scaling ** k, nsample))
        i, w = three_nn_numpy(levels[-2], levels[-1])
        interp_idx.append(i)
        interp_w.append(w)
    return levels, sample, group, interp_idx, interp_w


# ------------------------------------------------------------------------------------------ torch (any device)

def pairwise_sq_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """a (B, M, 3), b (B, N, 3) -> (B, M, N) squared Euclidean distances, exact (no |a|^2 - 2ab + |b|^2)."""
    d = torch.zeros(a.shape[0], a.shape[1], b.shape[1], dtype=a.dtype, device=a.device)
    for c in range(3):
        d.add_((a[..., c].unsqueeze(2) - b[..., c].unsqueeze(1)).square_())
    return d


def farthest_point_sample(pos: torch.Tensor, m: int) -> torch.Tensor:
    """pos (B, N, 3) -> (B, m) long; one batched step per pick, keeping only (B, N) distances."""
    bsz, n, _ = pos.shape
    idx = torch.zeros(bsz, m, dtype=torch.long, device=pos.device)
    nearest = torch.full((bsz, n), float("inf"), dtype=pos.dtype, device=pos.device)
    far = torch.zeros(bsz, dtype=torch.long, device=pos.device)
    rows = torch.arange(bsz, device=pos.device)
    for i in range(m):
        idx[:, i] = far
        d = ((pos - pos[rows, far].unsqueeze(1)) ** 2).sum(-1)                  # (B, N)
        torch.minimum(nearest, d, out=nearest)
        far = nearest.argmax(-1)
    return idx


def ball_query(d2: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """d2 (B, M, N) squared distances centres -> points  ->  (B, M, k) long (rule in the module docstring)."""
    n = d2.shape[-1]
    order = torch.arange(n, dtype=d2.dtype, device=d2.device)
    key = (d2 >= radius * radius).to(d2.dtype).mul_(n).add_(order)     # misses sort after all hits
    idx = key.topk(min(k, n), dim=-1, largest=False, sorted=True).values.long()  # (B, M, k) ascending
    return torch.where(idx >= n, idx[..., :1], idx)


def three_nn_weights(d2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """d2 (B, N, M) squared distances fine -> coarse  ->  idx (B, N, 3) long, w (B, N, 3)."""
    d2_3, idx = d2.topk(3, dim=-1, largest=False)
    w = 1.0 / (d2_3.sqrt() + 1e-8)
    return idx, w / w.sum(-1, keepdim=True)


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    return torch.gather(x, 1, idx.unsqueeze(-1).expand(*idx.shape, x.shape[-1]))


def _torch_geometry(pos: torch.Tensor, radius: float, radius_scaling: float, nsample: int, stages: int,
                    chunk: int = 16) -> Geometry:
    if pos.shape[0] > chunk:  # (B, M, N) blocks stay small
        return Geometry.cat([_torch_geometry(p, radius, radius_scaling, nsample, stages, chunk)
                             for p in pos.split(chunk)])
    levels, sample, group, interp_idx, interp_w = [pos], [], [], [], []
    for k in range(stages):
        p = levels[-1]                                                      # (B, N, 3)
        s = farthest_point_sample(p, p.shape[1] // 2)                       # (B, M)
        sample.append(s)
        levels.append(_gather(p, s))                                        # (B, M, 3)
        rows = pairwise_sq_dist(levels[-1], p)                              # (B, M, N) centres -> points
        group.append(ball_query(rows, radius * radius_scaling ** k, nsample))
        i, w = three_nn_weights(rows.transpose(1, 2))                       # (B, N, M) points -> centres
        interp_idx.append(i)
        interp_w.append(w)
    return Geometry(levels, sample, group, interp_idx, interp_w)


@torch.no_grad()
def build_geometry(pos: torch.Tensor, radius: float = 0.05, radius_scaling: float = 2.5,
                   nsample: int = 32, stages: int = 4) -> Geometry:
    """pos (B, N, 3) normalised positions -> Geometry on pos's device. Radii r_k = radius * radius_scaling**(k-1).
    CPU tensors take the numpy path, other devices the batched torch path."""
    if pos.device.type != "cpu":
        return _torch_geometry(pos, radius, radius_scaling, nsample, stages)
    clouds = [_cloud_geometry(p, radius, radius_scaling, nsample, stages) for p in pos.numpy()]
    stacked = [[torch.from_numpy(np.stack([c[f][k] for c in clouds])) for k in range(len(clouds[0][f]))]
               for f in range(5)]
    return Geometry(*stacked)
