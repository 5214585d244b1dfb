"""Export a training checkpoint as a shippable policy: model weights only, in half precision.

    python -m polarnet_ms.export --ckpt runs/od/step_1200.pt --out checkpoints/open_drawer.pt

The file keeps what a policy needs (model and point-cloud configs, task list, text encoder, versions,
and where it came from: source path, step, training config) and drops the optimiser and RNG state.
Floating-point tensors are stored as float16 (``--dtype float32`` keeps them); the policy loads them
into float32 modules. Prints the size and the largest weight change the rounding made.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from .checkpoint import CheckpointError, atomic_save, load_checkpoint

KEEP = ("schema", "step", "wall_s", "paused_s", "model_config", "train_config", "pointcloud", "tasks",
        "keeps_table_points", "text_encoder", "versions")


def export(src: str | Path, out: str | Path, dtype: torch.dtype = torch.float16) -> dict:
    ck = load_checkpoint(src)
    if "model" not in ck:
        raise CheckpointError(f"checkpoint {src} holds no model weights")
    weights = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in ck["model"].items()}
    for k, v in weights.items():
        if v.is_floating_point() and not torch.isfinite(v).all():
            raise CheckpointError(f"{k} does not fit in {dtype} (inf after conversion); use --dtype float32")
    exported = {k: ck[k] for k in KEEP if k in ck}
    exported.update(model=weights, weights_only=True, exported_from=str(src), dtype=str(dtype).removeprefix("torch."))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_save(exported, out)
    worst = max(float((v.float() - ck["model"][k].float()).abs().max())
                for k, v in weights.items() if v.is_floating_point())
    return {"out": str(out), "bytes": out.stat().st_size, "step": ck.get("step"), "max_abs_rounding": worst}


def main(argv: list[str] | None = None) -> int:
    from .cli import run_command

    p = argparse.ArgumentParser(prog="python -m polarnet_ms.export", description=__doc__.split("\n\n")[0])
    p.add_argument("--ckpt", required=True, help="training checkpoint (last.pt or step_<N>.pt)")
    p.add_argument("--out", required=True, help="where to write the exported checkpoint")
    p.add_argument("--dtype", choices=("float16", "bfloat16", "float32"), default="float16")
    args = p.parse_args(argv)
    return run_command(lambda: print(json.dumps(export(args.ckpt, args.out, getattr(torch, args.dtype)))),
                       (CheckpointError, OSError))


if __name__ == "__main__":
    sys.exit(main())
