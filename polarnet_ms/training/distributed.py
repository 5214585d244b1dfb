"""DDP under torchrun: joining the process group, and what the ranks agree on."""

from __future__ import annotations

import os

import torch


def join(device: torch.device) -> tuple[int, int, torch.device]:
    """-> (world size, rank, device); joins the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
        else:  # processes share the cores: one BLAS pool each of cores / local ranks
            local = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // local))
    return world, rank, device


def barrier(world: int) -> None:
    if world > 1:
        torch.distributed.barrier()


def agreed(flag: bool, world: int) -> bool:
    """``flag`` on any rank, on every rank (ranks must stop at the same step)."""
    if world == 1:
        return flag
    t = torch.tensor([float(flag)])
    torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
    return bool(t.item())


def ranks_in_sync(model) -> bool:
    """True when every rank holds the same parameters (DDP keeps them identical; a check, not a fix)."""
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    lo, hi = flat.clone(), flat.clone()
    torch.distributed.all_reduce(lo, op=torch.distributed.ReduceOp.MIN)
    torch.distributed.all_reduce(hi, op=torch.distributed.ReduceOp.MAX)
    return bool(torch.equal(lo, hi))
