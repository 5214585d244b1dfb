"""The tail of a set-abstraction block, ``max over neighbours (BatchNorm_train(h @ W^T))``, as one op.

Computed exactly as ``Linear(no bias) -> BatchNorm1d (batch statistics) -> amax over K``, with the
matrix products of the plain layers and nothing more (3 products of the layer's size: y = h W^T
forward, dh = dy W and dW = dy^T h backward), but with one pass over the layer's largest tensor
(R, K, C) where the plain layers make a dozen (normalise, max, the max's mask, BatchNorm's backward).

Why it is exact:
- BatchNorm is a per-channel affine map z = gamma * (y - mean) / std + beta. Where gamma >= 0 it is
  non-decreasing, so max_k z = gamma * (max_k y - mean) / std + beta. Where gamma < 0 the max of z is
  at the min of y; flipping the sign of that channel's weight row (y' = s * y, s = sign(gamma)) turns it
  into a max again, with mean' = s * mean and the same std: max_k z = |gamma| (max_k y' - mean') / std + beta.
- The forward pass runs in blocks of centres: each block's product y' = h W'^T is written once, and
  its max over K and its per-channel sums (about the first block's mean, so the variance does not
  cancel) are taken while the block is in cache.
- The backward pass of BatchNorm needs, per channel, only sum(dz) and sum(dz * y_hat) over all rows
  besides the sparse dz at the max:
      dy' = u + c0 + c1 * (y' - mean')    (u: nonzero only where y' equals its max over K; c0, c1 per channel)
  formed in place in the saved y' (block by block; ties share the gradient, as amax's backward does),
  then dh = dy' W' and dW' = dy'^T h.

Shapes: h (R, K, C_in) with R = B * M centres and K neighbours; weight (C, C_in); output (R, C).
Matrix products run in the autocast dtype when autocast is on (bf16 on CPU/CUDA); statistics and the
small per-channel algebra in float32 (float64 when the inputs are).
"""

from __future__ import annotations

import torch
import torch.nn as nn

BLOCK_BYTES = 2 << 20   # one block of y' (rows x C in the compute dtype): ~the size of a core's L2 cache


def _compute_dtype(t: torch.Tensor) -> torch.dtype:
    if torch.is_autocast_enabled(t.device.type):
        return torch.get_autocast_dtype(t.device.type)
    return torch.float32 if t.dtype in (torch.float16, torch.bfloat16) else t.dtype


def _block_centres(k: int, c: int, dtype: torch.dtype) -> int:
    """Centres per block so that a block of y' (centres * K rows, C channels) is ~BLOCK_BYTES."""
    item = torch.empty((), dtype=dtype).element_size()
    return max(1, BLOCK_BYTES // (k * c * item))


class _LinearBNMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, weight, gamma, beta, eps):
        dt = _compute_dtype(h)
        sd = torch.promote_types(dt, torch.float32)                                    # statistics dtype
        r, k, c_in = h.shape
        c = weight.shape[0]
        sign = torch.where(gamma >= 0, 1.0, -1.0).to(weight.dtype)                     # (C,)
        w_signed = weight * sign.unsqueeze(1)                                           # (C, C_in)
        with torch.autocast(h.device.type, enabled=False):
            hc = h.to(dt).contiguous()
            h2 = hc.view(r * k, c_in)
            wt = w_signed.to(dt).t()                                                    # (C_in, C)
            y = torch.empty(r * k, c, dtype=dt, device=h.device)                       # y' = h W'^T, kept for backward
            ymax = torch.empty(r, c, dtype=dt, device=h.device)
            s1 = torch.zeros(c, dtype=sd, device=h.device)
            s2 = torch.zeros(c, dtype=sd, device=h.device)
            shift = None
            step = _block_centres(k, c, dt)
            for s in range(0, r, step):
                e = min(r, s + step)
                yb = y[s * k:e * k]
                torch.mm(h2[s * k:e * k], wt, out=yb)
                torch.amax(yb.view(e - s, k, c), dim=1, out=ymax[s:e])
                # moments about the first block's mean, so that the variance does not cancel
                d = yb.to(sd)
                if shift is None:
                    shift = d.mean(0)
                d = d - shift
                s1 += d.sum(0)
                s2 += d.square_().sum(0)
            n = r * k
            mean_d = s1 / n
            mean = shift + mean_d                                                       # (C,) mean of y'
            var = (s2 / n - mean_d * mean_d).clamp_(min=0)                              # (C,) biased var
            inv_std = torch.rsqrt(var + eps)
            y_hat = (ymax.to(sd) - mean) * inv_std                                      # (R, C) y_hat' at the max
            out = y_hat * gamma.abs().to(sd) + beta.to(sd)
        ctx.save_for_backward(hc, y, ymax, w_signed, sign, gamma, y_hat, mean, inv_std)
        ctx.h_dtype = h.dtype
        ctx.done = False
        # mean and var of y itself (un-flipped) for the running statistics
        return out, mean * sign.to(sd), var

    @staticmethod
    def backward(ctx, g, _g_mean, _g_var):
        if ctx.done:   # y' was overwritten by the first backward pass
            raise RuntimeError("linear_bn_max: backward through the same graph twice is not supported")
        ctx.done = True
        hc, y, ymax, w_signed, sign, gamma, y_hat, mean, inv_std = ctx.saved_tensors
        dt = hc.dtype
        sd = torch.promote_types(dt, torch.float32)
        r, k, c_in = hc.shape
        n, c = r * k, y.shape[1]
        g = g.to(sd)                                                                    # (R, C)
        with torch.autocast(hc.device.type, enabled=False):
            a = gamma.abs().to(sd)
            ga = g * a                                                                  # dz at the max
            m1, m2 = ga.sum(0) / n, (ga * y_hat).sum(0) / n                             # means of dz, dz * y_hat
            c1 = -m2 * inv_std * inv_std                                                # (C,)
            c0 = -m1 * inv_std                                                          # (C,)
            u = ga * inv_std                                                            # (R, C) sparse part's values
            c0d, c1d, meand = c0.to(dt), c1.to(dt), mean.to(dt)
            w = w_signed.to(dt)
            dh = torch.empty(n, c_in, dtype=dt, device=hc.device)
            h2 = hc.view(n, c_in)
            step = _block_centres(k, c, dt)
            for s in range(0, r, step):
                e = min(r, s + step)
                yb = y[s * k:e * k]                                                     # becomes dy' in place
                yv = yb.view(e - s, k, c)
                hit = yv == ymax[s:e].unsqueeze(1)                                      # the max (ties share it, as amax)
                share = (u[s:e] / hit.sum(1)).to(dt).unsqueeze(1)                       # (centres, 1, C)
                torch.addcmul(c0d, yb.sub_(meand), c1d, out=yb)                         # c1 (y' - mean) + c0
                yv.add_(hit * share)
                torch.mm(yb, w, out=dh[s * k:e * k])
            dw_signed = torch.mm(y.t(), h2).to(sd)                                      # (C, C_in) = dy'^T h
            dgamma = (g * y_hat).sum(0) * sign.to(sd)
            dbeta = g.sum(0)
        dw = dw_signed * sign.to(sd).unsqueeze(1)
        return dh.view(r, k, c_in).to(ctx.h_dtype), dw.to(w_signed.dtype), dgamma.to(gamma.dtype), dbeta, None


def bn_affine(norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as y = x * scale + shift, (C,) each, so it folds into the preceding linear."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    return scale, norm.bias - norm.running_mean * scale


def linear_max(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """h (R, K, C_in) -> (R, C): amax over K of h W^T (+ bias, constant over K, added after the max), in
    blocks of centres so that the (R, K, C) product is never written out whole."""
    if torch.is_grad_enabled() and (h.requires_grad or weight.requires_grad):   # differentiable (eval mode with grad)
        return torch.nn.functional.linear(h, weight, bias).amax(dim=1)
    r, k, c_in = h.shape
    dt = _compute_dtype(h)
    with torch.autocast(h.device.type, enabled=False):
        h2 = h.to(dt).reshape(r * k, c_in)
        wt = weight.to(dt).t()
        out = torch.empty(r, weight.shape[0], dtype=dt, device=h.device)
        step = _block_centres(k, weight.shape[0], dt)
        for s in range(0, r, step):
            e = min(r, s + step)
            torch.amax(torch.mm(h2[s * k:e * k], wt).view(e - s, k, -1), dim=1, out=out[s:e])
        return out if bias is None else out + bias.to(dt)


def linear_bn_max(h: torch.Tensor, linear: nn.Linear, norm: nn.BatchNorm1d) -> torch.Tensor:
    """h (R, K, C_in) -> (R, C): amax over K of BatchNorm(linear(h)), batch statistics in training
    (running statistics updated as nn.BatchNorm1d does), folded running statistics in eval."""
    if not norm.training:
        scale, shift = bn_affine(norm)
        return linear_max(h, linear.weight * scale.unsqueeze(1), shift)
    out, mean, var = _LinearBNMax.apply(h, linear.weight, norm.weight, norm.bias, norm.eps)
    with torch.no_grad():
        n = h.shape[0] * h.shape[1]
        m = norm.momentum
        norm.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
        norm.running_var.mul_(1 - m).add_(var.detach() * (n / max(n - 1, 1)), alpha=m)
        norm.num_batches_tracked.add_(1)
    return out
