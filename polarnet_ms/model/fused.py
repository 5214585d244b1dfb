"""The tail of a set-abstraction block, ``max over neighbours (BatchNorm_train(h @ W^T))``, as one op.

Computed exactly as ``Linear(no bias) -> BatchNorm1d (batch statistics) -> amax over K``, but without
keeping the (R, K, C) activation for the backward pass, which is what makes the plain version slow on
a CPU (the largest tensor of every stage, normalised, reduced, and scattered back through three ops).

Why it is exact:
- BatchNorm is a per-channel affine map z = gamma * (y - mean) / std + beta. Where gamma >= 0 it is
  non-decreasing, so max_k z = gamma * (max_k y - mean) / std + beta. Where gamma < 0 the max of z is
  at the min of y; flipping the sign of that channel's weight row (y' = s * y, s = sign(gamma)) turns it
  into a max again, with mean' = s * mean and the same std: max_k z = |gamma| (max_k y' - mean') / std + beta.
- The backward pass of BatchNorm needs, per channel, only sum(dz) and sum(dz * y_hat) over all rows
  besides the sparse dz at the selected neighbours. With y' = h W'^T it becomes
      dy' = u + c0 + c1 * y'          (u: the sparse part; c0, c1: per-channel constants)
      dh  = u W' + c0 W' + h (W'^T diag(c1) W')          (no (R, K, C) tensor but u)
      dW' = u^T h + c0 (sum h)^T + diag(c1) W' (h^T h)
  so only h, the argmax indices (R, C) and the per-channel statistics are saved.

Shapes: h (R, K, C_in) with R = B * M centres and K neighbours; weight (C, C_in); output (R, C).
Matrix products run in the autocast dtype when autocast is on (bf16 on CPU/CUDA); statistics and the
small per-channel algebra in float32.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn


def _compute_dtype(t: torch.Tensor) -> torch.dtype:
    if torch.is_autocast_enabled(t.device.type):
        return torch.get_autocast_dtype(t.device.type)
    return torch.float32 if t.dtype in (torch.float16, torch.bfloat16) else t.dtype


def _row_moments(h2: torch.Tensor, sd: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """h2 (n, C_in) -> (sum over rows (C_in,), Gram h2^T h2 (C_in, C_in)), both in ``sd``, by matrix
    products (a column reduction is several times slower on a CPU). In a low-precision dtype each of
    up to 64 row blocks is reduced separately and the partial results are added in ``sd``, so every
    rounding of the product's output applies to 1/64 of the sum."""
    n, c_in = h2.shape
    blocks = math.gcd(n, 64) if h2.dtype != sd else 1
    h3 = h2.reshape(blocks, n // blocks, c_in)
    ones = torch.ones(blocks, 1, n // blocks, dtype=h2.dtype, device=h2.device)
    total = torch.bmm(ones, h3).to(sd).sum(0)[0]
    gram = torch.bmm(h3.transpose(1, 2), h3).to(sd).sum(0)
    return total, gram


class _LinearBNMax(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, weight, gamma, beta, eps):
        dt = _compute_dtype(h)
        sd = torch.promote_types(dt, torch.float32)                                    # statistics dtype
        r, k, c_in = h.shape
        sign = torch.where(gamma >= 0, 1.0, -1.0).to(weight.dtype)                     # (C,)
        w_signed = weight * sign.unsqueeze(1)                                           # (C, C_in)
        with torch.autocast(h.device.type, enabled=False):
            hc = h.to(dt)
            y = torch.matmul(hc.reshape(r * k, c_in), w_signed.to(dt).t())             # (R*K, C)
            h_sum, gram = _row_moments(hc.reshape(r * k, c_in), sd)
            wf = w_signed.to(sd)
            mean = h_sum @ wf.t() / (r * k)                                             # (C,) mean of y'
            var = (((wf @ gram) * wf).sum(1) / (r * k) - mean * mean).clamp_(min=0)    # (C,) biased var
            ymax, idx = y.reshape(r, k, -1).max(dim=1)                                  # (R, C)
            inv_std = torch.rsqrt(var + eps)
            y_hat = (ymax.to(sd) - mean) * inv_std                                     # (R, C) selected y_hat'
            out = y_hat * gamma.abs() + beta
        ctx.save_for_backward(hc, w_signed, sign, gamma, idx, y_hat, mean, inv_std, h_sum, gram)
        ctx.n, ctx.h_dtype = r * k, h.dtype
        # mean and var of y itself (un-flipped) for the running statistics
        return out, mean * sign.to(sd), var

    @staticmethod
    def backward(ctx, g, _g_mean, _g_var):
        hc, w_signed, sign, gamma, idx, y_hat, mean, inv_std, h_sum, gram = ctx.saved_tensors
        dt, n = hc.dtype, ctx.n
        sd = torch.promote_types(dt, torch.float32)
        r, k, c_in = hc.shape
        g = g.to(sd)                                                                    # (R, C)
        with torch.autocast(hc.device.type, enabled=False):
            a = gamma.abs().to(sd)
            d_yhat_sum = (g * a).sum(0)                                                 # (C,) sum of dz over rows
            d_yhat_dot = (g * a * y_hat).sum(0)                                         # (C,) sum of dz * y_hat
            m1, m2 = d_yhat_sum / n, d_yhat_dot / n
            c1 = -m2 * inv_std * inv_std                                                # (C,)
            c0 = -m1 * inv_std - mean * c1                                              # (C,)
            # u: (R, K, C), nonzero only at the selected neighbour of each (centre, channel); a flat
            # index_put_ (a scatter along K copies the whole tensor twice on CPU)
            c = g.shape[1]
            u = torch.zeros(r * k * c, dtype=dt, device=g.device)
            rows = torch.arange(r, device=g.device).unsqueeze(1) * k + idx              # (R, C) row in R*K
            flat = rows * c + torch.arange(c, device=g.device)
            u.index_put_((flat.reshape(-1),), (g * a * inv_std).to(dt).reshape(-1))
            u2, h2 = u.reshape(r * k, c), hc.reshape(r * k, c_in)
            wf = w_signed.to(sd)
            p = wf.t() @ (c1.unsqueeze(1) * wf)                                         # (C_in, C_in)
            dh = torch.addmm((c0 @ wf).to(dt).unsqueeze(0), h2, p.to(dt))               # dense part
            dh = torch.addmm(dh, u2, w_signed.to(dt))                                   # + u W'
            dw_signed = torch.matmul(u2.t(), h2).to(sd) + c0.unsqueeze(1) * h_sum + c1.unsqueeze(1) * (wf @ gram)
            dgamma = (g * y_hat).sum(0) * sign.to(sd)
            dbeta = g.sum(0)
        dw = dw_signed * sign.to(sd).unsqueeze(1)
        return dh.reshape(r, k, c_in).to(ctx.h_dtype), dw.to(w_signed.dtype), dgamma.to(gamma.dtype), dbeta, None


def bn_affine(norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as y = x * scale + shift, (C,) each, so it folds into the preceding linear."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    return scale, norm.bias - norm.running_mean * scale


def linear_bn_max(h: torch.Tensor, linear: nn.Linear, norm: nn.BatchNorm1d) -> torch.Tensor:
    """h (R, K, C_in) -> (R, C): amax over K of BatchNorm(linear(h)), batch statistics in training
    (running statistics updated as nn.BatchNorm1d does), folded running statistics in eval."""
    if not norm.training:
        scale, shift = bn_affine(norm)
        return torch.nn.functional.linear(h, linear.weight * scale.unsqueeze(1), shift).amax(dim=1)
    out, mean, var = _LinearBNMax.apply(h, linear.weight, norm.weight, norm.bias, norm.eps)
    with torch.no_grad():
        n = h.shape[0] * h.shape[1]
        m = norm.momentum
        norm.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
        norm.running_var.mul_(1 - m).add_(var.detach() * (n / max(n - 1, 1)), alpha=m)
        norm.num_batches_tracked.add_(1)
    return out
