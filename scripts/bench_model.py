"""PolarNet speed on this machine against its compute floor: the float32 baseline and the optimised path side by
side, in one run.

    .venv/bin/python scripts/bench_model.py [--width 64] [--episodes 8] [--keysteps 4] [--iters 3] [--json PATH]

Training step: one batch of ``episodes x keysteps`` keysteps (32 by default), 2048 points, forward +
backward + AdamW, geometry precomputed (as the loader's workers do); the clouds are ``--dataset``'s
(sampled as training samples them), else uniform random points (``synthetic_batch``: most of their small
balls hold one point, so the first stages' distinct pairs are far fewer than in real clouds):
- ``fp32``: the baseline -- the plain layers (SA tail as Linear -> BatchNorm -> max, cross-attention
  as nn.MultiheadAttention), float32, the system allocator (in a child process: the allocator is chosen
  at process start);
- ``fp32_tcmalloc``: the same layers and precision under tcmalloc (what the allocator alone gives);
- ``optimised``: what training runs by default (fused SA tail, projected FP, reassociated cross-attention,
  ``--precision auto``, tcmalloc), one process with all cores;
- ``optimised_2x1``: the same split over 2 gloo ranks of 1 thread each, each half the batch (DDP, as
  ``torchrun --nproc_per_node 2`` runs it), so the step's serial parts run side by side.
The compute floor: the step's matrix-product FLOPs (``torch.utils.flop_counter.FlopCounterMode`` over
forward + backward; everything else it does is memory traffic) divided by this CPU's matrix-product
peak in the precision the step runs in (the best of several 4096^2 products, float32 and bf16).
A per-module table gives each part's FLOPs and time (forward, backward), run alone on the inputs it
gets in the step, and the optimiser's time.
Geometry: FPS + ball query + 3-NN for one 32-keystep batch (the CPU path of the loader).
Inference: ``PolarNetPolicy.act`` on 4-camera 128x128 keysteps, preprocessing included, default
precision, and the network alone (geometry included), both against the floor of one keystep's FLOPs:
real keysteps of ``--dataset`` (a demo_gen task directory), else a synthetic scene (its cloud has ~480
points, tiled to 2048, which makes the neighbour searches slower than on real clouds). On CUDA (when
present) the same figures and the peak memory, for 8 and 16 episodes.
``--json PATH`` writes every figure (keys as printed: ``train_step_s``, ``flops_per_step``,
``matmul_peak_gflops``, ``native_bf16``, ``precision``, ``floor``, ``modules``, ``inference_ms``, ...).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from polarnet_ms.allocator import reexec_with_tcmalloc, tcmalloc_loaded
from polarnet_ms.data.cache import load_episode
from polarnet_ms.data.pointcloud import sample_points
from polarnet_ms.data.synthetic import make_episode
from polarnet_ms.model import build_polarnet
from polarnet_ms.model.fusion import Fusion
from polarnet_ms.model.pointnext import SetAbstraction
from polarnet_ms.policy import PolarNetPolicy
from polarnet_ms.precision import choose
from polarnet_ms.provenance import provenance
from polarnet_ms.training.checkpoints import save_checkpoint
from polarnet_ms.training.config import TrainConfig
from polarnet_ms.training.data import prepare_caches
from polarnet_ms.training.loop import forward
from polarnet_ms.training.loss import polarnet_loss
from polarnet_ms.training.optim import make_optimizer


def synthetic_batch(n: int, text_dim: int, g: torch.Generator) -> dict:
    """A training batch of n keysteps; targets (n, 9): [xyz, quat xyzw, open, ignore_collisions]."""
    fts = torch.randn(n, 2048, 10, generator=g)
    fts[..., :3] = torch.rand(n, 2048, 3, generator=g) * 2 - 1
    return dict(fts=fts, center=torch.zeros(n, 3), radius=torch.ones(n), step_id=torch.arange(n) % 12,
                state=torch.tensor([[0.1, 0, 1.1, 1, 0, 0, 0, 1]]).repeat(n, 1),
                txt=torch.randn(n, 9, text_dim, generator=g), txt_mask=torch.ones(n, 9, dtype=torch.bool),
                target=torch.tensor([[0.2, 0.1, 0.9, 1, 0, 0, 0, 0, 1]]).repeat(n, 1))


def step_batch(args, n: int, seed: int, text_dim: int = 384) -> dict:
    """n training keysteps: ``--dataset``'s clouds sampled as training samples them (its point-cloud cache,
    built when missing), with synthetic text; without ``--dataset``, ``synthetic_batch``. The clouds
    matter: uniform random points leave most small balls with one point (the ball query's padding, which
    the model computes once), real clouds lie on surfaces."""
    g = torch.Generator().manual_seed(seed)
    batch = synthetic_batch(n, text_dim, g)
    if args.dataset is None:
        return batch
    cfg = TrainConfig()
    [(cache, meta)] = prepare_caches([str(args.dataset)], cfg)
    rng = np.random.default_rng(seed)
    rows = []
    for i in rng.permutation(meta["num_episodes"]):
        ep = load_episode(cache, int(i))
        for t in range(len(ep["states"]) - 1):                          # the stop observation has no target
            fts = ep["fts"][ep["offsets"][t]:ep["offsets"][t + 1]]
            rows.append((sample_points(fts, cfg.npoints, rng), ep["centers"][t], ep["radii"][t], t,
                         ep["states"][t][:8], ep["states"][t + 1]))
        if len(rows) >= n:
            break
    for key, column in zip(("fts", "center", "radius", "step_id", "state", "target"), zip(*rows[:n])):
        batch[key] = torch.as_tensor(np.stack(column)).to(batch[key].dtype)
    return batch


def sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def matmul_peak_gflops(dtype: torch.dtype, size: int = 4096, reps: int = 5, budget_s: float = 12.0,
                       probe: bool = False) -> tuple[float, int]:
    """(GFLOP/s, n): the best of several n x n products (at least two; fewer than ``reps`` once
    ``budget_s`` is spent), n = ``size``. With ``probe`` (bf16 where it is emulated, ~1 GFLOP/s, so that a
    4096^2 product takes minutes) the largest power of 2 up to ``size`` whose product takes < ~0.5 s."""
    n = 512 if probe else size
    while n < size:
        a = torch.randn(n, n).to(dtype)
        t0 = time.perf_counter()
        torch.mm(a, a)
        if (time.perf_counter() - t0) * 8 > 4.0:
            break
        n *= 2
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    best, spent = 0.0, 0.0
    for i in range(reps):
        t0 = time.perf_counter()
        torch.mm(a, b)
        dt = time.perf_counter() - t0
        best, spent = max(best, 2 * n ** 3 / dt / 1e9), spent + dt
        if i >= 1 and spent > budget_s:
            break
    return best, n


def time_geometry(model, batch: dict, device: str, reps: int = 3) -> float:
    fts = batch["fts"].to(device)
    model.geometry(fts[:2])                                             # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        model.geometry(fts)
        sync(device)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def make_model(args, device: str, optimised: bool):
    torch.manual_seed(0)
    model = build_polarnet(args.width, args.layers).to(device).train()
    for mod in model.modules():
        if isinstance(mod, SetAbstraction):
            mod.fused = optimised
        if isinstance(mod, Fusion):
            mod.reassociate = optimised
    return model


def train_step(model, opt, batch: dict, device: str, bf16: bool) -> None:
    with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
        out = forward(model, batch, device)
    loss, _ = polarnet_loss({k: v.float() for k, v in out.items()}, batch["target"].to(device))
    opt.zero_grad()
    loss.backward()
    opt.step()
    sync(device)


def time_train_step(args, device: str, keysteps: int, optimised: bool, model=None) -> tuple[float, int]:
    """(median seconds of a training step, its matrix-product FLOPs); the first step (warm-up) is counted."""
    model = make_model(args, device, optimised) if model is None else model
    bf16 = optimised and choose("auto", torch.device(device)).bf16
    opt = make_optimizer(model, TrainConfig())
    batch = step_batch(args, keysteps, 0)
    batch["geometry"] = model.geometry(batch["fts"].to(device))
    with FlopCounterMode(display=False) as counter:
        train_step(model, opt, batch, device, bf16)
    times = []
    for _ in range(args.iters):
        t0 = time.perf_counter()
        train_step(model, opt, batch, device, bf16)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), int(counter.get_total_flops())


# ------------------------------------------------------------------------------------------ per module

def _parts(model) -> list[tuple[str, torch.nn.Module]]:
    enc, dec = model.encoder, model.decoder
    return ([("encoder.stem", enc.stem)] + [(f"encoder.stage{k + 1}", s) for k, s in enumerate(enc.stages)]
            + [("fusion (transformer)", model.fusion)]
            + [(f"decoder.stage{k + 1}", dec.stages[k]) for k in range(len(dec.stages) - 1, -1, -1)]
            + [("heads", model.position), ("heads", model.rotation)])


def _leaf(x):
    if isinstance(x, torch.Tensor) and x.is_floating_point():
        return x.detach().clone().requires_grad_(x.requires_grad)
    return x


def _outputs(out) -> list[torch.Tensor]:
    values = out.values() if isinstance(out, dict) else (out if isinstance(out, tuple) else [out])
    return [v for v in values if isinstance(v, torch.Tensor) and v.requires_grad]


def module_table(args, device: str, keysteps: int) -> list[dict]:
    """Each part of the optimised step run alone on the inputs it receives in the step: FLOPs and median
    seconds of its forward and of its backward (with a random output gradient); then the optimiser."""
    model = make_model(args, device, optimised=True)
    bf16 = choose("auto", torch.device(device)).bf16
    batch = step_batch(args, keysteps, 0)
    batch["geometry"] = model.geometry(batch["fts"].to(device))
    captured, hooks = {}, []

    def capture(name):
        def hook(mod, inputs):
            captured.setdefault(id(mod), (name, mod, [_leaf(x) for x in inputs]))   # returns None: inputs unchanged
        return hook

    for name, mod in _parts(model):
        hooks.append(mod.register_forward_pre_hook(capture(name)))
    with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
        forward(model, batch, device)
    for h in hooks:
        h.remove()
    rows: dict[str, dict] = {}
    g = torch.Generator().manual_seed(1)
    for name, mod, inputs in captured.values():
        row = rows.setdefault(name, {"part": name, "gflop_fwd": 0.0, "gflop_bwd": 0.0, "fwd_s": 0.0, "bwd_s": 0.0})
        fwd, bwd = [], []
        for rep in range(args.iters + 1):
            xs = [_leaf(x) for x in inputs]
            counter = FlopCounterMode(display=False) if rep == 0 else None
            t0 = time.perf_counter()
            with torch.autocast(torch.device(device).type, dtype=torch.bfloat16, enabled=bf16), (counter or _null()):
                outs = _outputs(mod(*xs))
            sync(device)
            t1 = time.perf_counter()
            grads = [torch.randn(o.shape, generator=g).to(o) for o in outs]
            t2 = time.perf_counter()
            with FlopCounterMode(display=False) if rep == 0 else _null() as bcounter:
                torch.autograd.backward(outs, grads)
            sync(device)
            t3 = time.perf_counter()
            if rep == 0:
                row["gflop_fwd"] += counter.get_total_flops() / 1e9
                row["gflop_bwd"] += bcounter.get_total_flops() / 1e9
            else:
                fwd.append(t1 - t0)
                bwd.append(t3 - t2)
        row["fwd_s"] += float(np.median(fwd))
        row["bwd_s"] += float(np.median(bwd))
    opt = make_optimizer(model, TrainConfig())
    steps = []
    for rep in range(args.iters + 1):
        t0 = time.perf_counter()
        opt.step()
        opt.zero_grad(set_to_none=False)
        sync(device)
        steps.append(time.perf_counter() - t0)
    rows["optimiser"] = {"part": "optimiser (AdamW + zero_grad)", "gflop_fwd": 0.0, "gflop_bwd": 0.0,
                         "fwd_s": float(np.median(steps[1:])), "bwd_s": 0.0}
    table = list(rows.values())
    d = opt.defaults                                                    # for comparison: not in the step
    fused = torch.optim.AdamW([{"params": g["params"], "weight_decay": g["weight_decay"]} for g in opt.param_groups],
                              lr=d["lr"], betas=d["betas"], eps=d["eps"], fused=True)
    steps = []
    for rep in range(args.iters + 1):
        t0 = time.perf_counter()
        fused.step()
        sync(device)
        steps.append(time.perf_counter() - t0)
    return table, float(np.median(steps[1:]))


class _null:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


# ------------------------------------------------------------------------------------------ 2 ranks x 1 thread

def _rank_main(rank: int, world: int, init_file: str, args, keysteps: int, queue) -> None:
    torch.set_num_threads(1)
    torch.distributed.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    model = make_model(args, "cpu", optimised=True)
    ddp = torch.nn.parallel.DistributedDataParallel(model)
    bf16 = choose("auto", torch.device("cpu")).bf16
    opt = make_optimizer(model, TrainConfig())
    batch = step_batch(args, keysteps // world, rank)
    batch["geometry"] = model.geometry(batch["fts"])
    times = []
    for i in range(args.iters + 1):
        torch.distributed.barrier()
        t0 = time.perf_counter()
        train_step(ddp, opt, batch, "cpu", bf16)
        times.append(time.perf_counter() - t0)
    if rank == 0:
        queue.put(float(np.median(times[1:])))
    torch.distributed.destroy_process_group()


def time_ranks_step(args, keysteps: int, world: int = 2) -> float:
    """Median step of ``world`` gloo ranks x 1 thread, each with keysteps / world of the batch."""
    import torch.multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.SimpleQueue()
    with tempfile.TemporaryDirectory() as tmp:
        mp.start_processes(_rank_main, args=(world, os.path.join(tmp, "init"), args, keysteps, queue),
                           nprocs=world, join=True, start_method="spawn")
    return queue.get()


# ------------------------------------------------------------------------------------------ inference

def inference_keysteps(dataset: Path | None) -> tuple[list, str, str]:
    """-> (keysteps, instruction, task): the first episode of ``dataset``, or a synthetic one."""
    if dataset is None:
        ep = make_episode(0, res=128)
    else:
        from polarnet_ms.data.dataset import DemoDataset

        ep = DemoDataset(dataset)[0]
    return ep.keysteps, ep.instructions[0], ep.task


def time_inference(args, device: str) -> dict:
    """Per keystep: ``act`` (preprocessing included) and the network alone (geometry included), median
    milliseconds, and one keystep's matrix-product FLOPs."""
    model = build_polarnet(args.width, args.layers)
    ckpt = Path(tempfile.gettempdir()) / "polarnet_bench.pt"
    cfg = TrainConfig(width=args.width, num_layers=args.layers)
    keysteps, instruction, task = inference_keysteps(args.dataset)
    save_checkpoint(ckpt, model.eval(), make_optimizer(model, cfg), 0, cfg, [task], "")
    policy = PolarNetPolicy.from_checkpoint(str(ckpt), device=device)
    policy.act(keysteps[0], instruction, 0)                             # warm-up, text encoded once
    times = []
    for i in range(args.iters * 5):
        t0 = time.perf_counter()
        policy.act(keysteps[i % len(keysteps)], instruction, i % 5)
        sync(device)
        times.append(time.perf_counter() - t0)
    b = step_batch(args, 1, 2, policy.model.cfg.text_dim)
    d = torch.device(device)
    inputs = [b[k].to(d) for k in ("fts", "center", "radius", "step_id", "state", "txt", "txt_mask")]
    net = []
    with torch.inference_mode(), torch.autocast(d.type, dtype=torch.bfloat16, enabled=policy.bf16):
        with FlopCounterMode(display=False) as counter:
            policy.model(*inputs)
        for _ in range(args.iters * 5):
            t0 = time.perf_counter()
            policy.model(*inputs)
            sync(device)
            net.append(time.perf_counter() - t0)
    ckpt.unlink(missing_ok=True)
    return {"act_ms": 1000 * float(np.median(times)), "network_ms": 1000 * float(np.median(net)),
            "flops": int(counter.get_total_flops()), "precision": "bf16" if policy.bf16 else "fp32"}


# ------------------------------------------------------------------------------------------ main

def baseline_step(args) -> tuple[float, int]:
    """The fp32 plain-layer step in a child process with the system allocator -> (seconds, FLOPs)."""
    env = dict(os.environ, POLARNET_ALLOCATOR="system")
    env["LD_PRELOAD"] = " ".join(x for x in env.get("LD_PRELOAD", "").split() if "tcmalloc" not in x)
    cmd = [sys.executable, __file__, "--baseline-step", "--width", str(args.width), "--layers", str(args.layers),
           "--episodes", str(args.episodes), "--keysteps", str(args.keysteps), "--iters", str(args.iters)]
    if args.dataset is not None:
        cmd += ["--dataset", str(args.dataset)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    seconds, flops = json.loads(out.strip().splitlines()[-1])
    return seconds, flops


def print_table(rows: list[dict], peak: float) -> None:
    print(f"  {'part':<30} {'GFLOP fwd':>9} {'GFLOP bwd':>9} {'fwd s':>7} {'bwd s':>7} {'floor s':>7} {'x floor':>7}")
    for r in rows:
        floor = (r["gflop_fwd"] + r["gflop_bwd"]) / peak
        ratio = f"{(r['fwd_s'] + r['bwd_s']) / floor:7.2f}" if floor > 0 else f"{'-':>7}"
        print(f"  {r['part']:<30} {r['gflop_fwd']:9.1f} {r['gflop_bwd']:9.1f} {r['fwd_s']:7.3f} {r['bwd_s']:7.3f} "
              f"{floor:7.3f} {ratio}")
    tot = {k: sum(r[k] for r in rows) for k in ("gflop_fwd", "gflop_bwd", "fwd_s", "bwd_s")}
    print(f"  {'sum of parts':<30} {tot['gflop_fwd']:9.1f} {tot['gflop_bwd']:9.1f} "
          f"{tot['fwd_s']:7.3f} {tot['bwd_s']:7.3f} "
          f"{(tot['gflop_fwd'] + tot['gflop_bwd']) / peak:7.3f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--keysteps", type=int, default=4, help="keysteps per episode in a training batch")
    p.add_argument("--iters", type=int, default=3, help="timed repetitions of each figure (after one warm-up)")
    p.add_argument("--json", type=Path, help="write the figures here")
    p.add_argument("--dataset", type=Path, help="real keysteps for the inference figure (e.g. data/demos/open_drawer)")
    p.add_argument("--no-ranks", action="store_true", help="skip the 2 ranks x 1 thread step")
    p.add_argument("--no-modules", action="store_true", help="skip the per-module table")
    p.add_argument("--baseline-step", action="store_true", help=argparse.SUPPRESS)  # internal: one fp32 step, JSON
    args = p.parse_args()
    n = args.episodes * args.keysteps
    if args.baseline_step:
        print(json.dumps(time_train_step(args, "cpu", n, optimised=False)))
        return
    info = provenance()
    prec = choose("auto", torch.device("cpu"))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"tcmalloc {'on' if tcmalloc_loaded() else 'off'}, "
          f"load average {load:.1f}; width {args.width}, {n} keysteps x 2048 points")
    print(f"precision: {prec}")
    print(f"parameters: {sum(q.numel() for q in build_polarnet(args.width, args.layers).parameters()):,}")
    result = {"device": "cpu", "keysteps": n, "width": args.width, "tcmalloc": tcmalloc_loaded(),
              "threads": torch.get_num_threads(), "load_average": load,
              "native_bf16": prec.bf16 if prec.reason.startswith("auto") else None,
              "precision": {"auto": prec.name, "reason": prec.reason},
              "versions": info["versions"], "machine": info["machine"]}
    (p32, n32), (p16, n16) = matmul_peak_gflops(torch.float32), matmul_peak_gflops(torch.bfloat16, probe=not prec.bf16)
    peaks = result["matmul_peak_gflops"] = {"fp32": p32, "bf16": p16}
    result["matmul_peak_size"] = {"fp32": n32, "bf16": n16}
    peak = peaks[prec.name]
    print(f"[cpu] matrix-product peak (best of several n^2 products): fp32 {p32:.0f} GFLOP/s (n = {n32}), "
          f"bf16 {p16:.1f} GFLOP/s (n = {n16}{'' if prec.bf16 else ', emulated'}); the floors below use {prec.name}")
    model = build_polarnet(args.width, args.layers)
    result["geometry_s"] = time_geometry(model, step_batch(args, n, 1), "cpu")
    print(f"[cpu] geometry (FPS, ball query, 3-NN) for {n} keysteps: {result['geometry_s']:.3f} s")
    fp32, fp32_flops = baseline_step(args)                              # child processes first: this process's
    ranks = None if args.no_ranks else time_ranks_step(args, n)        # allocator keeps what it frees
    fp32_tcmalloc, _ = time_train_step(args, "cpu", n, optimised=False)
    optimised, flops = time_train_step(args, "cpu", n, optimised=True)
    steps = result["train_step_s"] = {"fp32": fp32, "fp32_tcmalloc": fp32_tcmalloc, "optimised": optimised}
    result["flops_per_step"] = {"optimised": flops, "fp32": fp32_flops}
    if ranks is not None:
        steps["optimised_2x1"] = ranks
    floor = flops / (peak * 1e9)
    print(f"[cpu] train step: fp32 baseline {fp32:.2f} s | fp32 + tcmalloc {fp32_tcmalloc:.2f} s | "
          f"optimised {optimised:.2f} s (1 process x {torch.get_num_threads()} threads)"
          + (f" | 2 ranks x 1 thread {steps['optimised_2x1']:.2f} s" if "optimised_2x1" in steps else "")
          + f" | {fp32 / optimised:.1f}x the baseline")
    print(f"[cpu] train step FLOPs (matrix products, forward + backward): optimised {flops / 1e12:.3f} T, "
          f"baseline {fp32_flops / 1e12:.3f} T; floor {floor:.2f} s at {peak:.0f} GFLOP/s ({prec.name}): "
          f"optimised step = {optimised / floor:.2f}x the floor"
          + (f", 2 ranks x 1 thread {steps['optimised_2x1'] / floor:.2f}x" if "optimised_2x1" in steps else ""))
    result["floor"] = {"step_s": floor, "step_ratio": optimised / floor,
                       "step_ratio_2x1": steps["optimised_2x1"] / floor if "optimised_2x1" in steps else None}
    if not args.no_modules:
        result["modules"], result["adamw_fused_step_s"] = module_table(args, "cpu", n)
        print(f"[cpu] per module (run alone on its inputs in the step; floor = its FLOPs at {peak:.0f} GFLOP/s):")
        print_table(result["modules"], peak)
        parts = sum(r["fwd_s"] + r["bwd_s"] for r in result["modules"])
        print(f"  step - sum of parts (loss, concatenation, autograd glue): {optimised - parts:.3f} s; "
              f"AdamW(fused=True) would take {result['adamw_fused_step_s']:.3f} s instead of the optimiser row")
    inf = result["inference"] = time_inference(args, "cpu")
    result["inference_ms"] = inf["act_ms"]
    inf_floor = inf["flops"] / (peaks[inf["precision"]] * 1e9) * 1000
    result["floor"].update(inference_ms=inf_floor, inference_ratio=inf["act_ms"] / inf_floor,
                           inference_network_ratio=inf["network_ms"] / inf_floor)
    print(f"[cpu] inference per keystep ({inf['precision']}, {inf['flops'] / 1e9:.1f} GFLOP, "
          f"floor {inf_floor:.1f} ms): "
          f"act incl. preprocessing {inf['act_ms']:.1f} ms ({inf['act_ms'] / inf_floor:.2f}x the floor), "
          f"network incl. geometry {inf['network_ms']:.1f} ms ({inf['network_ms'] / inf_floor:.2f}x)")
    if torch.cuda.is_available():
        cuda = result["cuda"] = {"name": torch.cuda.get_device_name()}
        batch = step_batch(args, n, 1)
        cuda["geometry_s"] = time_geometry(model.cuda(), batch, "cuda")
        for episodes in (8, 16):
            torch.cuda.reset_peak_memory_stats()
            step, _ = time_train_step(args, "cuda", episodes * args.keysteps, optimised=True)
            cuda[f"train_step_s_{episodes}ep"] = step
            cuda[f"peak_gib_{episodes}ep"] = torch.cuda.max_memory_allocated() / 2**30
            print(f"[cuda] train step {episodes} episodes: {step:.3f} s, peak {cuda[f'peak_gib_{episodes}ep']:.2f} GiB")
        cuda["inference_ms"] = time_inference(args, "cuda")["act_ms"]
        print(f"[cuda] geometry {cuda['geometry_s']:.3f} s, inference {cuda['inference_ms']:.1f} ms/keystep")
    result["load_average_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"peak host RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB; "
          f"load average at the end {result['load_average_end']:.1f}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    reexec_with_tcmalloc()
    main()
