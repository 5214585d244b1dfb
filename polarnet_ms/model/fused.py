"""A set-abstraction block's per-(centre, neighbour) layers as one op, in blocks of centres.

    h1 = W_f f_j + W_dp dp  ->  BN1, ReLU  ->  W0  ->  BN0, ReLU  ->  W1  ->  BNt  ->  max over K

(training: batch statistics). The plain layers write and re-read a (R, K, C) tensor a dozen times
forward and twice that backward (each BatchNorm, ReLU and the max, and their backward); this op runs
the same matrix products, the plain layers' own count (1 forward, 2 backward each), block by block,
and writes only y0 = z1 W0^T (R*K x mid) and y' = h W1'^T (R*K x C) whole; the rest stays in a block,
in cache. Each BatchNorm's batch statistics are one pass over the blocks (forward), its two
per-channel sums another (backward).

Why the tail is exact:
- BatchNorm is a per-channel affine map z = gamma * (y - mean) / std + beta. Where gamma >= 0 it is
  non-decreasing, so max_k z = gamma * (max_k y - mean) / std + beta. Where gamma < 0 the max of z is
  at the min of y; flipping the sign of that channel's weight row (y' = s * y, s = sign(gamma)) turns it
  into a max again, with mean' = s * mean and the same std: max_k z = |gamma| (max_k y' - mean') / std + beta.
- Its backward needs, per channel, only sum(dz) and sum(dz * y_hat) over all rows besides the sparse dz
  at the max:
      dy' = u + c0 + c1 * (y' - mean')    (u: nonzero only where y' equals its max over K; c0, c1 per channel)
  formed in place in the saved y' (ties share the gradient, as amax's backward does), then
  dh = dy' W1' and dW1' = dy'^T h.
- Statistics are each block's mean and variance (the native BatchNorm kernel's two passes), merged
  pairwise (Chan et al.), so the variance does not cancel.
- Each pair is computed once (``Pairs``). The ball query pads a centre with fewer than K points in its
  ball with copies of its first hit, and a copy's rows are that hit's rows, so the layers run over the
  distinct pairs only (in the datasets' clouds 19-69 % of the first stage's pairs are copies, by task,
  1-23 % of the second's), with the copies counted where the reference counts them: in each BatchNorm's statistics
  (the first hit's row weighted by its copies) and in the gradient, which is linear in the copies'
  gradients once the forward values are fixed: the first hit's row carries the sum of its copies'
  (their shares of the max, the BatchNorms' per-row terms times the copies).

Matrix products run in the autocast dtype when autocast is on (bf16 on CPU/CUDA); statistics and the
small per-channel algebra in float32 (float64 when the inputs are). Eval mode (running statistics)
folds each BatchNorm into its Linear (``bn_affine``) and runs the chain block by block (``sa_chain_eval``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

BLOCK_BYTES = 8 << 20   # one block of y' (rows x C, compute dtype): its working set (~2x) inside the L3 cache


def _compute_dtype(t: torch.Tensor) -> torch.dtype:
    if torch.is_autocast_enabled(t.device.type):
        return torch.get_autocast_dtype(t.device.type)
    return torch.float32 if t.dtype in (torch.float16, torch.bfloat16) else t.dtype


def _block_centres(k: int, c: int, dtype: torch.dtype) -> int:
    """Centres per block so that a block of y' (centres * K rows, C channels) is ~BLOCK_BYTES."""
    item = torch.empty((), dtype=dtype).element_size()
    return max(1, BLOCK_BYTES // (k * c * item))


def _relu_backward(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """``grad`` zeroed in place where the ReLU's output ``out`` is 0, in one pass (a bool mask and
    masked_fill_ take ~7x longer on CPU)."""
    return torch.ops.aten.threshold_backward.grad_input(grad, out, 0, grad_input=grad)


def _bn_grad_sums(dz: torch.Tensor, x: torch.Tensor, mean: torch.Tensor, inv: torch.Tensor,
                  sd: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """A block's BatchNorm parameter gradients: (sum dz, sum dz (x - mean) inv) over its rows, (C,) each in ``sd``,
    from the native BatchNorm backward kernel asked for those two only (one fused pass, no input gradient
    written; ~3x faster on CPU than a subtraction, a product and two sums)."""
    _, dgamma, dbeta = torch.ops.aten.native_batch_norm_backward(
        dz, x, None, None, None, mean, inv, True, 0.0, [False, True, True])
    return dbeta.to(sd), dgamma.to(sd)


def _bn_backward_affine(a, m1, m2, mean, inv) -> tuple[torch.Tensor, torch.Tensor]:
    """Training BatchNorm's input gradient a (dz - m1 - (x - mean) inv m2) written as a dz + p x + q: -> (p, q),
    each (C,)."""
    p = -a * m2 * inv
    return p, -a * m1 - p * mean


def _block_moments(x: torch.Tensor, sd: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows x (n, C) -> their per-channel mean and biased variance, (C,) each in ``sd``, from one call of the
    native training BatchNorm kernel (two passes, ~3x faster on CPU than a shift, a square and two sums; its
    normalised output is dropped). A float weight makes it keep bf16 rows' statistics in float32; eps 0 keeps
    the variance exact up to rounding; a constant channel reports inverse std 0, i.e. variance 0."""
    weight = torch.ones(x.shape[1], dtype=torch.float32, device=x.device) if x.element_size() < 4 else None
    _, mean, inv = torch.native_batch_norm(x, weight, None, None, None, True, 0.0, 0.0)
    inv = inv.to(sd)
    return mean.to(sd), torch.where(inv > 0, inv.reciprocal().square(), 0.0)


class _Moments:
    """Per-channel mean and biased variance of rows added block by block: each block's own moments
    (``_block_moments``) merged by Chan, Golub and LeVeque's pairwise update, in ``sd``, so that no sum of
    squares about a distant mean cancels."""

    def __init__(self, c: int, sd: torch.dtype, device):
        self.mean = torch.zeros(c, dtype=sd, device=device)
        self.m2 = torch.zeros(c, dtype=sd, device=device)               # sum of squared deviations
        self.n = 0

    def _merge(self, n: int, mean: torch.Tensor, m2: torch.Tensor) -> None:
        total = self.n + n
        delta = mean - self.mean
        self.mean += delta * (n / total)
        self.m2 += m2 + delta.square() * (self.n * n / total)
        self.n = total

    def add(self, x: torch.Tensor, c: int = 1, extra: int = 0) -> None:
        """Rows x, in groups of c whose first row counts 1 + extra times."""
        mean, var = _block_moments(x, self.mean.dtype)
        self._merge(x.shape[0], mean, var * x.shape[0])
        if extra:
            first = x[::c].contiguous()
            mean, var = _block_moments(first, self.mean.dtype)
            self._merge(extra * first.shape[0], mean, var * (extra * first.shape[0]))

    def result(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.mean, self.m2 / self.n

    def affine(self, gamma, beta, eps: float) -> tuple[torch.Tensor, ...]:
        """Training BN over the rows added, as y = a x + c: -> (mean, var, inv std, a, c), each (C,) in ``sd``."""
        mean, var = self.result()
        inv = torch.rsqrt(var + eps)
        a = gamma.to(mean.dtype) * inv
        return mean, var, inv, a, beta.to(mean.dtype) - mean * a


@dataclass(frozen=True)
class Pairs:
    """A ball query's distinct (centre, neighbour) pairs, centres ordered by how many they have.
    A centre's pairs are its slots that are not copies of its first hit (slot 0), in slot order, so its
    first hit comes first and stands for 1 + (K - c) of the reference's rows (c: the centre's pairs)."""
    rows: torch.Tensor                    # (U,) rows of pf: the neighbour of each pair
    centre: torch.Tensor                  # (U,) the centre (row of the (R, K) query) of each pair
    order: torch.Tensor                   # (R,) centres in the pairs' order
    runs: tuple[tuple[int, int], ...]     # (c, centres): consecutive centres in ``order`` with c pairs each
    k: int                                # K: slots per centre (R * K rows in the reference)
    inverse: torch.Tensor | None          # (R,) each centre's place in ``order`` (None: order is 0..R-1)

    def blocks(self, channels: int, dtype: torch.dtype) -> list[tuple[int, int, int, int, int]]:
        """(pair rows a:b, ordered centres r0:r1, c) blocks of one run each, y' (rows x channels) ~BLOCK_BYTES."""
        out, a, r0 = [], 0, 0
        for c, n in self.runs:
            step = _block_centres(c, channels, dtype)
            for s in range(0, n, step):
                e = min(n, s + step)
                out.append((a + s * c, a + e * c, r0 + s, r0 + e, c))
            a, r0 = a + n * c, r0 + n
        return out


def distinct_pairs(group: torch.Tensor) -> Pairs:
    """group (R, K) rows of pf per centre -> its distinct pairs (only the copies of slot 0 are dropped)."""
    r, k = group.shape
    keep = group != group[:, :1]
    keep[:, 0] = True
    counts = keep.sum(1)                                                # (R,)
    if bool((counts == k).all()):                                       # no copies: the query as it is
        centre = torch.arange(r, device=group.device)
        return Pairs(group.reshape(-1), centre.repeat_interleave(k), centre, ((k, r),), k, None)
    order = torch.argsort(counts, stable=True)
    values, lengths = torch.unique_consecutive(counts[order], return_counts=True)
    kept = keep[order]
    return Pairs(group[order][kept], order.unsqueeze(1).expand(r, k)[kept], order,
                 tuple(zip(values.tolist(), lengths.tolist())), k, torch.argsort(order))


class _SAChain(torch.autograd.Function):
    """A set-abstraction block's per-(centre, neighbour) chain as one op, in blocks of centres:
        h1 = pf[g] + dp W_dp^T;  z1 = relu(BN1(h1));  h = relu(BN0(z1 W0^T));  out = max_K BNt(h W1^T)
    with the plain layers' matrix products only (forward 1 each, backward 2 each; h1 and z1 are
    recomputed from the per-point pf, whose gather and 3-wide product are ~1 % of the stage's work),
    over the distinct pairs (``Pairs``; out in its centre order). Only y0 = z1 W0^T (pairs x mid) and
    y' = h W1'^T (pairs x C) are written out; every other per-pair tensor lives in one block, in cache.
    BatchNorms take batch statistics, so each one is a pass over the blocks: its statistics first
    (forward), its two per-channel sums first (backward)."""

    @staticmethod
    def forward(ctx, pf, dp, pairs, w_dp, g1, b1, w0, g0, b0, w1, gt, bt, eps1, eps0, epst):
        gidx = pairs.rows                                               # (U,) rows of pf
        dt = _compute_dtype(pf)
        sd = torch.promote_types(dt, torch.float32)
        dev = pf.device
        k, rows, mid, c = pairs.k, gidx.numel(), w0.shape[0], w1.shape[0]
        r = len(pairs.order)
        sign = torch.where(gt >= 0, 1.0, -1.0).to(w1.dtype)  # (C,): the tail max as a max (module doc)
        with torch.autocast(dev.type, enabled=False):
            pf_, dp_ = pf.to(dt), dp.to(dt)
            wdp_t, w0_t = w_dp.to(dt).t(), w0.to(dt).t()
            w1s = w1 * sign.unsqueeze(1)
            w1s_t = w1s.to(dt).t()
            blocks = pairs.blocks(c, dt)

            def first(a, b):                                                            # h1 rows a:b
                h1 = torch.index_select(pf_, 0, gidx[a:b])
                return torch.addmm(h1, dp_[a:b], wdp_t, out=h1)  # (addmm_ escapes the FLOP counter)

            mom = _Moments(mid, sd, dev)
            for a, b, _, _, n in blocks:
                mom.add(first(a, b), n, k - n)
            mean1, var1, inv1, a1, c1 = mom.affine(g1, b1, eps1)
            a1d, c1d = a1.to(dt), c1.to(dt)
            y0 = torch.empty(rows, mid, dtype=dt, device=dev)
            mom = _Moments(mid, sd, dev)
            for a, b, _, _, n in blocks:
                z1 = first(a, b)
                torch.addcmul(c1d, z1, a1d, out=z1).relu_()
                torch.mm(z1, w0_t, out=y0[a:b])
                mom.add(y0[a:b], n, k - n)
            mean0, var0, inv0, a0, c0 = mom.affine(g0, b0, eps0)
            a0d, c0d = a0.to(dt), c0.to(dt)
            y = torch.empty(rows, c, dtype=dt, device=dev)
            ymax = torch.empty(r, c, dtype=dt, device=dev)
            mom = _Moments(c, sd, dev)
            for a, b, r0, r1, n in blocks:
                h = torch.addcmul(c0d, y0[a:b], a0d).relu_()
                torch.mm(h, w1s_t, out=y[a:b])
                torch.amax(y[a:b].view(-1, n, c), dim=1, out=ymax[r0:r1])
                mom.add(y[a:b], n, k - n)
            meant, vart = mom.result()
            invt = torch.rsqrt(vart + epst)
            y_hat = (ymax.to(sd) - meant) * invt                                        # (R, C)
            out = y_hat * gt.abs().to(sd) + bt.to(sd)
        ctx.save_for_backward(pf_, dp_, gidx, y0, y, ymax, w_dp, w0, w1s, sign, gt, y_hat,
                              mean1, inv1, a1, c1, mean0, inv0, a0, c0, meant, invt)
        ctx.k, ctx.r, ctx.blocks, ctx.done = k, r, blocks, False
        ctx.types = (pf.dtype, w_dp.dtype, w0.dtype, w1.dtype)
        stats = (mean1, var1, mean0, var0, meant * sign.to(sd), vart)
        ctx.mark_non_differentiable(*stats)
        return (out, *stats)

    @staticmethod
    def backward(ctx, g, *_):
        if ctx.done:   # y' was overwritten by the first backward pass
            raise RuntimeError("sa_chain: backward through the same graph twice is not supported")
        ctx.done = True
        (pf_, dp_, gidx, y0, y, ymax, w_dp, w0, w1s, sign, gt, y_hat,
         mean1, inv1, a1, c1, mean0, inv0, a0, c0, meant, invt) = ctx.saved_tensors
        k, blocks = ctx.k, ctx.blocks
        dt, dev = y0.dtype, y0.device
        sd = torch.promote_types(dt, torch.float32)
        rows, mid, c = y0.shape[0], y0.shape[1], y.shape[1]
        rk = ctx.r * k                                                  # the reference's rows: copies counted
        g = g.to(sd)
        with torch.autocast(dev.type, enabled=False):
            wdp_t, w0d, w1d = w_dp.to(dt).t(), w0.to(dt), w1s.to(dt)
            a1d, c1d, a0d, c0d = a1.to(dt), c1.to(dt), a0.to(dt), c0.to(dt)

            def first(a, b):
                h1 = torch.index_select(pf_, 0, gidx[a:b])
                return torch.addmm(h1, dp_[a:b], wdp_t, out=h1)  # (addmm_ escapes the FLOP counter)

            def copies(x, n):   # a block's per-row terms, summed over each first hit's copies
                if n < k:
                    x[::n].mul_(1 + k - n)
                return x

            # the tail: dy' = u + c0t + c1t (y' - mean') = u + k0t + c1t y', formed in place in y'; then dW1' and
            # dh; dz0 = dh through the ReLU. Each BatchNorm backward below, dx = a (dz - m1 - x_hat m2), is one
            # affine map of (x, dz) per channel as well: two addcmuls, their per-channel factors in ``sd``.
            ga = g * gt.abs().to(sd)
            c1t = -(ga * y_hat).sum(0) / rk * invt * invt
            c0t = -ga.sum(0) / rk * invt
            k0t, c1t = (c0t - c1t * meant).to(dt), c1t.to(dt)
            u = ga * invt
            dw1 = torch.zeros(c, mid, dtype=sd, device=dev)
            dz = torch.empty(rows, mid, dtype=dt, device=dev)
            s0, s0x = torch.zeros(mid, dtype=sd, device=dev), torch.zeros(mid, dtype=sd, device=dev)
            for a, b, r0, r1, n in blocks:
                h = torch.addcmul(c0d, y0[a:b], a0d).relu_()
                yb = y[a:b]
                yv = yb.view(-1, n, c)
                hit = yv == ymax[r0:r1].unsqueeze(1)                                    # ties share, as amax
                ties = hit.view(torch.uint8).sum(1, dtype=torch.uint8)                  # K <= 255
                if n < k:
                    ties.add_(hit[:, 0].view(torch.uint8), alpha=k - n)                 # the first hit's copies
                share = (u[r0:r1] / ties).to(dt).unsqueeze(1)
                torch.addcmul(k0t, yb, c1t, out=yb)
                copies(yv.addcmul_(hit, share).view(-1, c), n)
                dw1 += torch.mm(yb.t(), h).to(sd)
                dzb = _relu_backward(torch.mm(yb, w1d, out=dz[a:b]), h)
                ds, dsx = _bn_grad_sums(dzb, y0[a:b], mean0, inv0, sd)
                s0 += ds
                s0x += dsx                                                              # sum dz x0_hat
            dg0, db0 = s0x, s0
            # BN0 and W0: dy0 = a0 (dz0 - m1 - x0_hat m2); dW0 = dy0^T z1; dz1 = dy0 W0 through the ReLU
            dy0_y, dy0_c = _bn_backward_affine(a0, s0 / rk, s0x / rk, mean0, inv0)
            dw0 = torch.zeros(mid, mid, dtype=sd, device=dev)
            s1, s1x = torch.zeros(mid, dtype=sd, device=dev), torch.zeros(mid, dtype=sd, device=dev)
            for a, b, _, _, n in blocks:
                dy0 = copies(torch.addcmul(dy0_c, y0[a:b], dy0_y), n).addcmul_(dz[a:b], a0).to(dt)
                h1 = first(a, b)
                z1 = torch.addcmul(c1d, h1, a1d).relu_()
                dw0 += torch.mm(dy0.t(), z1).to(sd)
                dz1 = _relu_backward(torch.mm(dy0, w0d, out=dz[a:b]), z1)
                ds, dsx = _bn_grad_sums(dz1, h1, mean1, inv1, sd)
                s1 += ds
                s1x += dsx
            dg1, db1 = s1x, s1
            # BN1 and the first conv: dh1 = a1 (dz1 - m1 - x1_hat m2) -> pf rows (scatter-add), W_dp
            dh1_h, dh1_c = _bn_backward_affine(a1, s1 / rk, s1x / rk, mean1, inv1)
            dpf = torch.zeros(pf_.shape, dtype=sd, device=dev)
            dwdp = torch.zeros(mid, 3, dtype=sd, device=dev)
            for a, b, _, _, n in blocks:
                dh1 = copies(torch.addcmul(dh1_c, first(a, b), dh1_h), n).addcmul_(dz[a:b], a1)
                dpf.index_add_(0, gidx[a:b], dh1)
                dwdp += torch.mm(dp_[a:b].t().to(sd), dh1).t()              # (3 x mid): ~5x faster than N = 3
            dgt = (g * y_hat).sum(0) * sign.to(sd)
            dbt = g.sum(0)
        t_pf, t_wdp, t_w0, t_w1 = ctx.types
        return (dpf.to(t_pf), None, None, dwdp.to(t_wdp), dg1, db1, dw0.to(t_w0), dg0, db0,
                (dw1 * sign.to(sd).unsqueeze(1)).to(t_w1), dgt, dbt, None, None, None)


def _update_running(norm: nn.BatchNorm1d, mean: torch.Tensor, var: torch.Tensor, n: int) -> None:
    """What nn.BatchNorm1d does to its running statistics in training (biased var -> unbiased)."""
    with torch.no_grad():
        m = norm.momentum
        norm.running_mean.mul_(1 - m).add_(mean.to(norm.running_mean.dtype), alpha=m)
        norm.running_var.mul_(1 - m).add_(var.to(norm.running_var.dtype) * (n / max(n - 1, 1)), alpha=m)
        norm.num_batches_tracked.add_(1)


def sa_chain(pf: torch.Tensor, dp: torch.Tensor, pairs: Pairs, first_dp: nn.Linear, first_norm: nn.BatchNorm1d,
             mlp0, mlp1) -> torch.Tensor:
    """Training-mode SA chain: pf (P, mid) per-point W_f f, pairs a ball query's distinct pairs (R centres),
    dp (U, 3) their relative positions / r; mlp0 / mlp1 LinearBN modules -> (R, C) max over K, centres in
    the query's order."""
    out, m1, v1, m0, v0, mt, vt = _SAChain.apply(
        pf, dp, pairs, first_dp.weight, first_norm.weight, first_norm.bias, mlp0.linear.weight,
        mlp0.norm.weight, mlp0.norm.bias, mlp1.linear.weight, mlp1.norm.weight, mlp1.norm.bias, first_norm.eps,
        mlp0.norm.eps, mlp1.norm.eps)
    n = len(pairs.order) * pairs.k
    for norm, mean, var in ((first_norm, m1, v1), (mlp0.norm, m0, v0), (mlp1.norm, mt, vt)):
        _update_running(norm, mean, var, n)
    return out if pairs.inverse is None else out.index_select(0, pairs.inverse)


def sa_chain_eval(pf: torch.Tensor, dp: torch.Tensor, pairs: Pairs, w_dp: torch.Tensor, w0: torch.Tensor,
                  b0: torch.Tensor, w1: torch.Tensor, b1: torch.Tensor) -> torch.Tensor:
    """Inference SA chain, each BatchNorm folded into its Linear (``bn_affine``), over the distinct pairs,
    block by block: pf (P, mid) per-point first conv with its shift, dp (U, 3) -> (R, C) max over K of
    relu(relu(pf[g] + dp W_dp^T) W0^T + b0) W1^T, + b1 (constant over K, added after the max); centres in
    the query's order."""
    dt = _compute_dtype(pf)
    c = w1.shape[0]
    with torch.autocast(pf.device.type, enabled=False):
        pf_, dp_, wdp_t, w0_t, w1_t, b0_ = (t.to(dt) for t in (pf, dp, w_dp.t(), w0.t(), w1.t(), b0))
        out = torch.empty(len(pairs.order), c, dtype=dt, device=pf.device)
        for a, b, r0, r1, n in pairs.blocks(c, dt):
            h1 = torch.index_select(pf_, 0, pairs.rows[a:b])
            h = torch.addmm(b0_, torch.addmm(h1, dp_[a:b], wdp_t, out=h1).relu_(), w0_t).relu_()
            torch.amax(torch.mm(h, w1_t).view(-1, n, c), dim=1, out=out[r0:r1])
        out += b1.to(dt)
    return out if pairs.inverse is None else out.index_select(0, pairs.inverse)


def bn_affine(norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as y = x * scale + shift, (C,) each, so it folds into the preceding linear."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    return scale, norm.bias - norm.running_mean * scale
