"""PolarNet speed on this machine: training iterations/s, inference ms per keystep, peak memory.

    .venv/bin/python scripts/bench_model.py [--width 64] [--layers 2] [--iters 3] [--keysteps 6]

Training: one batch = 8 episodes x ``--keysteps`` keysteps (flattened), 2048 points, full
forward + backward + AdamW step, with geometry in the forward and precomputed (as a loader worker
would). Inference: ``PolarNetPolicy.act`` on a synthetic 4-camera 128x128 keystep, including the point
cloud preprocessing. Runs on CPU, and on CUDA too when available.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from model_fixtures import make_episode  # noqa: E402

from polarnet_ms import train  # noqa: E402
from polarnet_ms.data.pointcloud import PointCloudConfig, process_keystep  # noqa: E402
from polarnet_ms.model import build_polarnet  # noqa: E402
from polarnet_ms.policy import PolarNetPolicy  # noqa: E402


def batch(n: int, text_dim: int, g: torch.Generator) -> dict:
    fts = torch.randn(n, 2048, 10, generator=g)
    fts[..., :3] = torch.rand(n, 2048, 3, generator=g) * 2 - 1
    return dict(fts=fts, center=torch.zeros(n, 3), radius=torch.ones(n), step_id=torch.arange(n) % 12,
                state=torch.tensor([[0.1, 0, 1.1, 1, 0, 0, 0, 1]]).repeat(n, 1),
                txt=torch.randn(n, 9, text_dim, generator=g), txt_mask=torch.ones(n, 9, dtype=torch.bool),
                target=torch.tensor([[0.2, 0.1, 0.9, 1, 0, 0, 0, 0]]).repeat(n, 1))


def bench_train(device: str, args) -> None:
    g = torch.Generator().manual_seed(0)
    model = build_polarnet(args.width, args.layers).to(device).train()
    opt = train.make_optimizer(model, train.TrainConfig())
    b = batch(8 * args.keysteps, 384, g)
    for precompute in (False, True):
        times, geo_s = [], 0.0
        for i in range(args.iters + 1):
            t0 = time.perf_counter()
            bb = dict(b)
            if precompute:
                bb["geometry"] = model.geometry(b["fts"])
                geo_s = time.perf_counter() - t0
                t0 = time.perf_counter()
            loss, _ = train.polarnet_loss(train.forward(model, bb, device), bb["target"].to(device))
            opt.zero_grad()
            loss.backward()
            opt.step()
            if device == "cuda":
                torch.cuda.synchronize()
            if i:  # first iteration is warm-up
                times.append(time.perf_counter() - t0)
        label = "geometry precomputed (loader)" if precompute else "geometry in forward"
        extra = f", geometry alone {geo_s:.2f} s/batch" if precompute else ""
        print(f"[{device}] train {label}: {1 / np.mean(times):.3f} it/s ({np.mean(times):.2f} s/it, "
              f"{8 * args.keysteps} keysteps/batch{extra})")


def bench_infer(device: str, args, ckpt: Path, precision: str) -> None:
    policy = PolarNetPolicy.from_checkpoint(str(ckpt), device=device, precision=precision)
    ep = make_episode(0, res=128)
    policy.act(ep.keysteps[0], ep.instructions[0], 0)          # warm-up, text encoded once
    t_all, t_pre = [], []
    for i in range(args.iters * 3):
        ks = ep.keysteps[i % len(ep.keysteps)]
        t0 = time.perf_counter()
        process_keystep(ks, ep.task, policy.pc)
        t_pre.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        policy.act(ks, ep.instructions[0], i % 5)
        if device == "cuda":
            torch.cuda.synchronize()
        t_all.append(time.perf_counter() - t0)
    print(f"[{device}, {precision}{' = bf16' if policy.bf16 else ''}] inference {1000 * np.median(t_all):.1f} "
          f"ms/keystep median (preprocessing alone "
          f"{1000 * np.median(t_pre):.1f} ms, {len(ep.keysteps[0].cameras)} cameras 128x128)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--iters", type=int, default=3)
    p.add_argument("--keysteps", type=int, default=6, help="keysteps per episode in a training batch")
    args = p.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    model = build_polarnet(args.width, args.layers)
    print(f"parameters: {sum(q.numel() for q in model.parameters()):,} (text_dim 384)")
    ckpt = Path("/tmp/polarnet_bench.pt")
    cfg = train.TrainConfig(width=args.width, num_layers=args.layers)
    opt = train.make_optimizer(model, cfg)
    train.save_checkpoint(ckpt, model.eval(), opt, 0, cfg, ["pick_red_block"], "")
    for device in ["cpu"] + (["cuda"] if torch.cuda.is_available() else []):
        for precision in ("fp32", "auto"):
            bench_infer(device, args, ckpt, precision)
        bench_train(device, args)
        if device == "cuda":
            print(f"[cuda] peak memory {torch.cuda.max_memory_allocated() / 2**30:.2f} GiB")
    print(f"peak host RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")


if __name__ == "__main__":
    main()
