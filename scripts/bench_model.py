"""PolarNet speed on this machine: the float32 baseline and the optimised path side by side, in one run.

    .venv/bin/python scripts/bench_model.py [--width 64] [--episodes 8] [--keysteps 4] [--iters 3] [--json PATH]

Training step: one batch of ``episodes x keysteps`` keysteps (32 by default), 2048 points, forward +
backward + AdamW, geometry precomputed (as the loader's workers do):
- ``fp32``: the baseline -- the plain layers (SA tail as Linear -> BatchNorm -> max), float32, the
  system allocator (measured in a child process: the allocator is chosen at process start);
- ``fp32_tcmalloc``: the same layers and precision under tcmalloc (what the allocator alone gives);
- ``optimised``: what training runs by default (fused SA tail, projected FP, ``--precision auto``,
  tcmalloc).
Geometry: FPS + ball query + 3-NN for one 32-keystep batch (the CPU path of the loader).
Inference: ``PolarNetPolicy.act`` on 4-camera 128x128 keysteps, preprocessing included, default
precision: real keysteps of ``--dataset`` (a demo_gen task directory), else a synthetic scene (its
cloud has ~480 points, tiled to 2048, which makes the neighbour searches slower than on real clouds). On CUDA (when present) the same figures and the peak memory, for 8 and 16 episodes.
``--json PATH`` writes {"train_step_s": {"fp32", "optimised"}, "geometry_s", "inference_ms", ...}.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from polarnet_ms import train
from polarnet_ms.allocator import reexec_with_tcmalloc, tcmalloc_loaded
from polarnet_ms.data.synthetic import make_episode
from polarnet_ms.model import build_polarnet
from polarnet_ms.model.pointnext import SetAbstraction
from polarnet_ms.policy import PolarNetPolicy
from polarnet_ms.precision import use_bf16
from polarnet_ms.provenance import provenance


def synthetic_batch(n: int, text_dim: int, g: torch.Generator) -> dict:
    fts = torch.randn(n, 2048, 10, generator=g)
    fts[..., :3] = torch.rand(n, 2048, 3, generator=g) * 2 - 1
    return dict(fts=fts, center=torch.zeros(n, 3), radius=torch.ones(n), step_id=torch.arange(n) % 12,
                state=torch.tensor([[0.1, 0, 1.1, 1, 0, 0, 0, 1]]).repeat(n, 1),
                txt=torch.randn(n, 9, text_dim, generator=g), txt_mask=torch.ones(n, 9, dtype=torch.bool),
                target=torch.tensor([[0.2, 0.1, 0.9, 1, 0, 0, 0, 0]]).repeat(n, 1))


def time_geometry(model, batch: dict, device: str, reps: int = 3) -> float:
    fts = batch["fts"].to(device)
    model.geometry(fts[:2])                                             # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        model.geometry(fts)
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def time_train_step(args, device: str, keysteps: int, optimised: bool) -> float:
    """Median seconds of a training step (first one is warm-up)."""
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    model = build_polarnet(args.width, args.layers).to(device).train()
    for mod in model.modules():
        if isinstance(mod, SetAbstraction):
            mod.fused = optimised
    bf16 = optimised and use_bf16("auto", torch.device(device))
    opt = train.make_optimizer(model, train.TrainConfig())
    batch = synthetic_batch(keysteps, 384, g)
    batch["geometry"] = model.geometry(batch["fts"].to(device))
    times = []
    for i in range(args.iters + 1):
        t0 = time.perf_counter()
        with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
            out = train.forward(model, batch, device)
        loss, _ = train.polarnet_loss({k: v.float() for k, v in out.items()}, batch["target"].to(device))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if device == "cuda":
            torch.cuda.synchronize()
        if i:
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def inference_keysteps(dataset: Path | None) -> tuple[list, str, str]:
    """-> (keysteps, instruction, task): the first episode of ``dataset``, or a synthetic one."""
    if dataset is None:
        ep = make_episode(0, res=128)
    else:
        from polarnet_ms.data.dataset import DemoDataset

        ep = DemoDataset(dataset)[0]
    return ep.keysteps, ep.instructions[0], ep.task


def time_inference(args, device: str) -> float:
    model = build_polarnet(args.width, args.layers)
    ckpt = Path("/tmp/polarnet_bench.pt")
    cfg = train.TrainConfig(width=args.width, num_layers=args.layers)
    keysteps, instruction, task = inference_keysteps(args.dataset)
    train.save_checkpoint(ckpt, model.eval(), train.make_optimizer(model, cfg), 0, cfg, [task], "")
    policy = PolarNetPolicy.from_checkpoint(str(ckpt), device=device)
    policy.act(keysteps[0], instruction, 0)                             # warm-up, text encoded once
    times = []
    for i in range(args.iters * 5):
        t0 = time.perf_counter()
        policy.act(keysteps[i % len(keysteps)], instruction, i % 5)
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def baseline_step(args) -> float:
    """The fp32 plain-layer step in a child process with the system allocator."""
    env = dict(os.environ, POLARNET_ALLOCATOR="system")
    env["LD_PRELOAD"] = " ".join(x for x in env.get("LD_PRELOAD", "").split() if "tcmalloc" not in x)
    cmd = [sys.executable, __file__, "--baseline-step", "--width", str(args.width), "--layers", str(args.layers),
           "--episodes", str(args.episodes), "--keysteps", str(args.keysteps), "--iters", str(args.iters)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out.strip().splitlines()[-1]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--keysteps", type=int, default=4, help="keysteps per episode in a training batch")
    p.add_argument("--iters", type=int, default=3)
    p.add_argument("--json", type=Path, help="write the figures here")
    p.add_argument("--dataset", type=Path, help="real keysteps for the inference figure (e.g. data/demos/open_drawer)")
    p.add_argument("--baseline-step", action="store_true", help=argparse.SUPPRESS)  # internal: one fp32 step, JSON
    args = p.parse_args()
    n = args.episodes * args.keysteps
    if args.baseline_step:
        print(json.dumps(time_train_step(args, "cpu", n, optimised=False)))
        return
    info = provenance()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, tcmalloc {'on' if tcmalloc_loaded() else 'off'}, "
          f"native bf16 {use_bf16('auto', torch.device('cpu'))}; width {args.width}, {n} keysteps x 2048 points")
    print(f"parameters: {sum(q.numel() for q in build_polarnet(args.width, args.layers).parameters()):,}")
    result = {"device": "cpu", "keysteps": n, "width": args.width, "tcmalloc": tcmalloc_loaded(),
              "versions": info["versions"], "machine": info["machine"]}
    model = build_polarnet(args.width, args.layers)
    result["geometry_s"] = time_geometry(model, synthetic_batch(n, 384, torch.Generator().manual_seed(1)), "cpu")
    print(f"[cpu] geometry (FPS, ball query, 3-NN) for {n} keysteps: {result['geometry_s']:.3f} s")
    fp32 = baseline_step(args)
    fp32_tcmalloc = time_train_step(args, "cpu", n, optimised=False)
    optimised = time_train_step(args, "cpu", n, optimised=True)
    result["train_step_s"] = {"fp32": fp32, "optimised": optimised, "fp32_tcmalloc": fp32_tcmalloc}
    print(f"[cpu] train step: fp32 baseline {fp32:.2f} s | fp32 + tcmalloc {fp32_tcmalloc:.2f} s | "
          f"optimised {optimised:.2f} s | {fp32 / optimised:.1f}x the baseline")
    result["inference_ms"] = time_inference(args, "cpu")
    print(f"[cpu] inference incl. preprocessing: {result['inference_ms']:.1f} ms/keystep (median)")
    if torch.cuda.is_available():
        cuda = result["cuda"] = {"name": torch.cuda.get_device_name()}
        cuda["geometry_s"] = time_geometry(model.cuda(), synthetic_batch(n, 384, torch.Generator().manual_seed(1)), "cuda")
        for episodes in (8, 16):
            torch.cuda.reset_peak_memory_stats()
            step = time_train_step(args, "cuda", episodes * args.keysteps, optimised=True)
            cuda[f"train_step_s_{episodes}ep"] = step
            cuda[f"peak_gib_{episodes}ep"] = torch.cuda.max_memory_allocated() / 2**30
            print(f"[cuda] train step {episodes} episodes: {step:.3f} s, peak {cuda[f'peak_gib_{episodes}ep']:.2f} GiB")
        cuda["inference_ms"] = time_inference(args, "cuda")
        print(f"[cuda] geometry {cuda['geometry_s']:.3f} s, inference {cuda['inference_ms']:.1f} ms/keystep")
    print(f"peak host RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    reexec_with_tcmalloc()
    main()
