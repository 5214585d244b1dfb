"""The optimiser (AdamW, no decay on biases) and the learning-rate schedule (linear warm-up and decay)."""

from __future__ import annotations

import torch

from .config import REWARM_STEPS, TrainConfig


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    decay = [p for n, p in model.named_parameters() if p.requires_grad and "bias" not in n]
    no_decay = [p for n, p in model.named_parameters() if p.requires_grad and "bias" in n]
    return torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                              {"params": no_decay, "weight_decay": 0.0}],
                             lr=cfg.lr, betas=(0.9, 0.98), eps=1e-6)


def lr_factor(step: int, cfg: TrainConfig, rewarm_from: int | None = None) -> float:
    """Linear warmup, then linear decay to num_steps, floored at 1e-5 (reference warmup_linear); a stage
    continued at step ``rewarm_from`` without optimiser state ramps up over REWARM_STEPS first."""
    if step < cfg.warmup_steps:
        factor = max(step / cfg.warmup_steps, 1e-5)
    else:
        factor = max((cfg.num_steps - step) / max(cfg.num_steps - cfg.warmup_steps, 1), 1e-5)
    if rewarm_from is not None:
        factor *= min(1.0, (step - rewarm_from + 1) / REWARM_STEPS)
    return factor
