"""Action heads (PolarNet, CoRL 2023: heatmap + offset position, max-pooled rotation/open).

Position: a heatmap over the N_0 input points plus per-point offsets, in the normalised frame, then
un-normalised to world metres. Rotation and open state: from the max-pooled pre-decoder fused features.
The same MLP can also predict PerAct's ignore-collisions flag, a logit trained like the open state
(an addition to the paper's head, which predicts pose and open state only).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .rotation import bin_centres_to_quat


class PositionHead(nn.Module):
    def __init__(self, width: int, temperature: float = 0.1, dropout: float = 0.0):
        super().__init__()
        self.temperature = temperature
        self.out = nn.Sequential(nn.Dropout(dropout), nn.Linear(width, 4))  # 1x1 Conv1d

    def forward(self, f0, p0, center, radius):
        # f0 (B, N, w) decoder features, p0 (B, N, 3) normalised points, center (B, 3) m, radius (B,) m
        # -> position (B, 3) world metres, log-heatmap (B, N)
        x = self.out(f0)                                                    # (B, N, 4)
        log_heat = F.log_softmax(x[..., 0] / self.temperature, dim=-1)      # (B, N)
        target = p0 + x[..., 1:]                                            # (B, N, 3) normalised
        pos_n = (log_heat.exp().unsqueeze(-1) * target).sum(1)              # (B, 3) normalised
        return pos_n * radius.unsqueeze(-1) + center, log_heat


class RotationOpenHead(nn.Module):
    """Rotation, open logit and (with ``collision``) an ignore-collisions logit, from one MLP.

    ``rotation_bins`` 0: a quaternion regressed directly (the paper). n > 0: each Euler angle classified
    into n bins (``polarnet_ms.model.rotation``), trained with cross-entropy; the quaternion returned is
    that of the most likely bins' centres. ``local_width`` > 0: the MLP also reads a (B, local_width)
    feature beside the max-pooled one (PolarNet's ``rotation_local`` option: the decoder features at the
    predicted position).
    """

    def __init__(self, c_in: int, dropout: float = 0.0, collision: bool = False, rotation_bins: int = 0,
                 local_width: int = 0):
        super().__init__()
        self.bins = rotation_bins
        self.rot_dim = 3 * rotation_bins if rotation_bins else 4
        self.mlp = nn.Sequential(nn.Linear(c_in + local_width, c_in // 2), nn.LeakyReLU(0.02), nn.Dropout(dropout),
                                 nn.Linear(c_in // 2, self.rot_dim + (2 if collision else 1)))

    @staticmethod
    def output_rows(rotation_bins: int, collision: bool) -> dict[str, slice]:
        """The last layer's output rows by meaning: ``rotation`` (4 or 3 x bins), ``open``, ``collision``."""
        r = 3 * rotation_bins if rotation_bins else 4
        rows = {"rotation": slice(0, r), "open": slice(r, r + 1)}
        return {**rows, "collision": slice(r + 1, r + 2)} if collision else rows

    def forward(self, fused, local=None) -> dict:
        # fused (B, M, 24w), local (B, local_width) or None -> quat (B, 4) xyzw unit norm, open_logit (B,),
        # [collision_logit (B,)], [rot_logits (B, 3, bins)]
        pooled = fused.amax(dim=1)                                          # (B, 24w)
        out = self.mlp(pooled if local is None else torch.cat([pooled, local.to(pooled.dtype)], dim=-1))
        r = self.rot_dim
        heads = {"open_logit": out[:, r]}
        if out.shape[1] > r + 1:
            heads["collision_logit"] = out[:, r + 1]
        if self.bins:
            logits = out[:, :r].unflatten(1, (3, self.bins))                 # (B, 3, bins)
            heads["rot_logits"] = logits
            heads["quat"] = bin_centres_to_quat(logits.argmax(-1), self.bins)
        else:
            heads["quat"] = F.normalize(out[:, :4], dim=-1)
        return heads
