"""Multimodal fusion at the coarsest level (PolarNet, CoRL 2023; official `polarnet/models/`): 128 point
tokens attend to each other and,
by cross-attention, to the instruction's token features.

Point tokens: ctx = Linear(16w -> 8w)(f4) (the reference's 1x1 Conv1d) + PE_step(t)
+ ActionEmbedding(gripper state) + Linear(3 -> 8w)(p4).

The transformer is ``nn.TransformerDecoder`` (its parameters, its self-attention and feed-forward blocks);
its cross-attention to the L text tokens is computed with the query and output projections moved onto
the text side (``cross_attention``), exact by associativity: with L * heads < d (9 * 8 < 512 here) the
d x d products per point token become products with L * heads columns. ``Fusion.reassociate = False``
runs ``nn.TransformerDecoder`` as is (the reference the tests compare with).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .rotation import quat_to_euler_xyz


class StepEncoding(nn.Module):
    """Fixed sinusoidal encoding of the absolute keystep index, table (max_len, d)."""

    def __init__(self, d: int, max_len: int = 25):
        super().__init__()
        pos = torch.arange(max_len, dtype=torch.float32).unsqueeze(1)
        div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
        pe = torch.zeros(max_len, d)
        pe[:, 0::2] = torch.sin(pos * div)
        pe[:, 1::2] = torch.cos(pos * div)
        self.register_buffer("pe", pe, persistent=False)

    def forward(self, step_ids: torch.Tensor) -> torch.Tensor:
        # step_ids (B,) long -> (B, d); indices past max_len reuse the last row
        return self.pe[step_ids.clamp(max=self.pe.shape[0] - 1)]


class ActionEmbedding(nn.Module):
    """Gripper state [x, y, z (world metres), qx, qy, qz, qw, open] -> (B, d):
    LayerNorm(Linear(xyz) + Linear([sin e, cos e]) + Embedding(open)), e = Euler xyz of q."""

    def __init__(self, d: int):
        super().__init__()
        self.pos = nn.Linear(3, d)
        self.rot = nn.Linear(6, d)
        self.open = nn.Embedding(2, d)
        self.norm = nn.LayerNorm(d, eps=1e-12)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        e = quat_to_euler_xyz(state[:, 3:7])                                # (B, 3) rad
        rot = torch.cat([e.sin(), e.cos()], dim=-1)                         # (B, 6)
        return self.norm(self.pos(state[:, :3]) + self.rot(rot) + self.open(state[:, 7].round().long()))


def cross_attention(mha: nn.MultiheadAttention, x: torch.Tensor, mem: torch.Tensor,
                    pad: torch.Tensor | None) -> torch.Tensor:
    """``mha(x, mem, mem, key_padding_mask=pad, need_weights=False)[0]`` (batch_first, bool ``pad`` True =
    ignored token, dropout on the attention weights in training), reassociated. Per head h:
        scores = (x W_qh^T + b_qh) k_h^T / sqrt(dh) = x (W_qh^T k_h^T / sqrt(dh)) + b_qh k_h^T / sqrt(dh)
        out    = sum_h A_h v_h W_oh^T + b_o = [A_1 .. A_H] [v_1 W_o1^T; ..; v_H W_oH^T] + b_o
    where W_oh is W_o's columns of head h: the (d, d) products with the M point tokens become
    (d, H * L) and (H * L, d) ones, and W_q, W_o meet the L text tokens only.
    x (B, M, d), mem (B, L, d) -> (B, M, d)."""
    b, m, d = x.shape
    n_tok, heads = mem.shape[1], mha.num_heads
    dh = d // heads
    w_q, w_k, w_v = mha.in_proj_weight.chunk(3)
    b_q, b_k, b_v = mha.in_proj_bias.chunk(3)
    k = F.linear(mem, w_k, b_k).view(b, n_tok, heads, dh).transpose(1, 2)            # (B, H, L, dh)
    v = F.linear(mem, w_v, b_v).view(b, n_tok, heads, dh).transpose(1, 2)            # (B, H, L, dh)
    k = k * dh ** -0.5
    kq = torch.matmul(k, w_q.view(heads, dh, d))                                      # (B, H, L, d)
    bias = torch.matmul(k, b_q.view(heads, dh, 1)).view(b, 1, heads, n_tok)            # (B, 1, H, L)
    scores = torch.matmul(x, kq.reshape(b, heads * n_tok, d).transpose(1, 2)).view(b, m, heads, n_tok) + bias
    if pad is not None:
        scores = scores.masked_fill(pad.view(b, 1, 1, n_tok), float("-inf"))
    attn = F.dropout(torch.softmax(scores, dim=-1), p=mha.dropout, training=mha.training)  # (B, M, H, L)
    w_o = mha.out_proj.weight.view(d, heads, dh).permute(1, 2, 0)                     # (H, dh, d): W_oh^T
    vo = torch.matmul(v, w_o)                                                         # (B, H, L, d)
    return torch.baddbmm(mha.out_proj.bias, attn.reshape(b, m, heads * n_tok), vo.reshape(b, heads * n_tok, d))


def reassociation_pays(m: int, n_tok: int, d: int, heads: int) -> bool:
    """Whether ``cross_attention`` takes fewer multiply-adds than the plain form (per sample):
    plain 2 M d^2 (W_q, W_o) + 2 M L d; reassociated 2 L d^2 (W_q, W_o onto the tokens) + 2 M H L d."""
    return 2 * n_tok * d * d + 2 * m * heads * n_tok * d < 2 * m * d * d + 2 * m * n_tok * d


def decoder_layer(layer: nn.TransformerDecoderLayer, x: torch.Tensor, mem: torch.Tensor,
                  pad: torch.Tensor | None) -> torch.Tensor:
    """``layer(x, mem, memory_key_padding_mask=pad)`` for a post-LN layer, its cross-attention reassociated."""
    x = layer.norm1(x + layer.dropout1(layer.self_attn(x, x, x, need_weights=False)[0]))
    x = layer.norm2(x + layer.dropout2(cross_attention(layer.multihead_attn, x, mem, pad)))
    return layer.norm3(x + layer.dropout3(layer.linear2(layer.dropout(layer.activation(layer.linear1(x))))))


class Fusion(nn.Module):
    """(f4, p4, step, gripper state, text tokens) -> ctx (B, M, d) with d = 8w, M = 128 tokens."""

    reassociate = True

    def __init__(self, c_in: int, d: int, text_dim: int, num_layers: int, nhead: int = 8, max_steps: int = 25):
        super().__init__()
        self.proj = nn.Linear(c_in, d)
        self.step = StepEncoding(d, max_steps)
        self.action = ActionEmbedding(d)
        self.point_pos = nn.Linear(3, d)
        self.text = nn.Linear(text_dim, d)
        layer = nn.TransformerDecoderLayer(d, nhead, dim_feedforward=4 * d, dropout=0.1, activation="gelu",
                                           layer_norm_eps=1e-12, batch_first=True, norm_first=False)
        self.transformer = nn.TransformerDecoder(layer, num_layers)  # post-LN, no final norm

    def forward(self, f4, p4, step_ids, state, txt, txt_mask):
        # f4 (B, M, 16w), p4 (B, M, 3) normalised, step_ids (B,), state (B, 8), txt (B, L, D_text),
        # txt_mask (B, L) bool True = real token  ->  (B, M, 8w)
        tok = self.proj(f4)                                                 # (B, M, d)
        tok = tok + (self.step(step_ids) + self.action(state)).unsqueeze(1) + self.point_pos(p4)
        mem = self.text(txt)
        first = self.transformer.layers[0]
        if not (self.reassociate and not first.norm_first and self.transformer.norm is None and
                reassociation_pays(tok.shape[1], mem.shape[1], tok.shape[2], first.multihead_attn.num_heads)):
            return self.transformer(tok, mem, memory_key_padding_mask=~txt_mask)
        for layer in self.transformer.layers:
            tok = decoder_layer(layer, tok, mem, ~txt_mask)
        return tok
