"""Multimodal fusion at the coarsest level (PolarNet, CoRL 2023; official `polarnet/models/`): 128 point tokens attend to each other and,
by cross-attention, to the instruction's token features.

Point tokens: ctx = Linear(16w -> 8w)(f4) (the reference's 1x1 Conv1d) + PE_step(t) + ActionEmbedding(gripper state) + Linear(3 -> 8w)(p4).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn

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


class Fusion(nn.Module):
    """(f4, p4, step, gripper state, text tokens) -> ctx (B, M, d) with d = 8w, M = 128 tokens."""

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
        return self.transformer(tok, self.text(txt), memory_key_padding_mask=~txt_mask)
