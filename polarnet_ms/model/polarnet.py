"""PolarNet (CoRL 2023): PointNeXt-S U-Net with a language-conditioned transformer at the bottleneck.

    fts (B, N, C) ──stem+4 SA──► f0..f4 ──┬─► f4 (B, M=N/16, 16w)
                                          └─► Fusion(f4, p4, step, gripper state, text) ─► ctx (B, M, 8w)
    fused = [f4 ‖ ctx] (B, M, 24w) ──4 FP──► f0' (B, N, w) ──► PositionHead ─► xyz (world m)
    fused ──max over M──► RotationOpenHead ─► quaternion xyzw, open logit (, ignore-collisions logit)
    (option rotation_local, not in the paper: the head also reads f0' weighted by the position heatmap)

Features are channels-last throughout. Input channels 0..2 are the normalised positions ((xyz - center) / radius);
the other channels are the
optional features of ``polarnet_ms.data.pointcloud`` (rgb, normal, height).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn

from .fusion import Fusion
from .geometry import Geometry, build_geometry
from .heads import PositionHead, RotationOpenHead
from .pointnext import PointNextDecoder, PointNextEncoder


@dataclass
class PolarNetConfig:
    in_channels: int = 10      # xyz_n(3) + rgb(3) + normal(3) + height(1)
    width: int = 64            # PointNeXt-S c64
    num_layers: int = 2        # transformer decoder layers
    text_dim: int = 384        # token feature width of the text encoder (CLIP 512, MiniLM 384)
    nhead: int = 8
    max_steps: int = 25        # sinusoidal step table size
    radius: float = 0.05       # first ball-query radius, normalised units
    radius_scaling: float = 2.5
    nsample: int = 32
    heatmap_temp: float = 0.1
    dropout: float = 0.0       # head dropout (MODEL.dropout)
    collision_head: bool = True  # also predict PerAct's ignore-collisions flag (not in the paper's head)
    rotation_bins: int = 0     # 0: regress a quaternion (the paper); n: classify Euler angles in n bins
    rotation_local: bool = False  # also read rotation/open from the decoder features under the heatmap

    @classmethod
    def from_dict(cls, d: dict) -> "PolarNetConfig":
        """The config a checkpoint stored; checkpoints from before the collision head have none."""
        return cls(**{"collision_head": False, **d})


class PolarNet(nn.Module):
    def __init__(self, cfg: PolarNetConfig):
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.encoder = PointNextEncoder(cfg.in_channels, w, cfg.radius, cfg.radius_scaling)
        self.fusion = Fusion(16 * w, 8 * w, cfg.text_dim, cfg.num_layers, cfg.nhead, cfg.max_steps)
        self.decoder = PointNextDecoder([w, 2 * w, 4 * w, 8 * w, 24 * w])
        self.position = PositionHead(w, cfg.heatmap_temp, cfg.dropout)
        self.rotation = RotationOpenHead(24 * w, cfg.dropout, cfg.collision_head, cfg.rotation_bins,
                                         local_width=w if cfg.rotation_local else 0)

    def geometry(self, fts: torch.Tensor) -> Geometry:
        """fts (B, N, C) -> sampling/grouping indices (what the data loader may precompute)."""
        return build_geometry(fts[..., :3].contiguous(), self.cfg.radius,
                              self.cfg.radius_scaling, self.cfg.nsample)

    def forward(self, fts, center, radius, step_ids, state, txt, txt_mask, geometry: Geometry | None = None):
        # fts (B, N, C); center (B, 3) m; radius (B,) m; step_ids (B,) long; state (B, 8) current gripper
        # [xyz m, quat xyzw, open]; txt (B, L, D_text); txt_mask (B, L) bool; geometry from .geometry(fts)
        geo = self.geometry(fts) if geometry is None else geometry
        feats = self.encoder(fts, geo)                                      # levels 0..4
        ctx = self.fusion(feats[4], geo.pos[4], step_ids, state, txt, txt_mask)  # (B, M, 8w)
        fused = torch.cat([feats[4], ctx], dim=-1)                          # (B, M, 24w)
        f0 = self.decoder(feats[:4] + [fused], geo)                         # (B, N, w)
        pos, log_heat = self.position(f0, geo.pos[0], center, radius)
        heat = log_heat.exp()                                               # (B, N) over the input points
        # quat (B, 4), open_logit (B,), collision_logit (B,) > 0: ignore collisions, rot_logits (B, 3, bins)
        # with rotation_local: the decoder features where the heatmap points, (B, w); the heatmap is not
        # moved by the rotation loss (its weights are detached)
        local = (heat.detach().unsqueeze(-1) * f0).sum(1) if self.cfg.rotation_local else None
        points = geo.pos[0] * radius.view(-1, 1, 1) + center.unsqueeze(1)  # (B, N, 3) world metres
        return {"pos": pos, "heatmap": heat, "heatmap_log": log_heat, "points": points, **self.rotation(fused, local)}


def build_polarnet(width: int = 64, num_layers: int = 2, **kwargs) -> PolarNet:
    """PolarNet with PointNeXt-S width ``width`` and ``num_layers`` transformer layers; other fields of
    PolarNetConfig as keywords (in_channels, text_dim, ...)."""
    return PolarNet(PolarNetConfig(width=width, num_layers=num_layers, **kwargs))
