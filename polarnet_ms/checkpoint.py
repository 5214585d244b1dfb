"""PolarNet checkpoints: the one place that writes and reads them (training, the policy, the evaluator).

Two kinds, one schema:
- a training checkpoint (``OUT/last.pt``, ``OUT/step_<N>.pt``): model and optimiser state, RNG state,
  step, every config, package versions — what ``--resume`` needs;
- an exported checkpoint (``python -m polarnet_ms.export``): the model weights only, in half
  precision, with the configs and provenance a policy needs (``"weights_only": True``).
Writes are atomic (:func:`polarnet_ms.atomic.atomic_path`: a per-process temporary name, then rename), so an
interrupted save keeps the old file and ranks of a distributed run never write into each other's temporary files.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .atomic import atomic_path

CHECKPOINT_SCHEMA = 1


class CheckpointError(Exception):
    """A checkpoint that is missing, unreadable or incompatible; the message is one line."""


def atomic_save(obj, path: Path) -> None:
    """``torch.save(obj, path)``, atomically."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def load_checkpoint(path: str | Path) -> dict:
    """Read and check a checkpoint; CheckpointError on a missing, corrupt or incompatible file."""
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} not found") from None
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise CheckpointError(f"cannot read checkpoint {path}: {type(e).__name__}") from None
    if not isinstance(ck, dict) or ck.get("schema") != CHECKPOINT_SCHEMA:
        found = ck.get("schema") if isinstance(ck, dict) else None
        raise CheckpointError(f"checkpoint {path} has schema {found}, this code reads {CHECKPOINT_SCHEMA}")
    return ck
