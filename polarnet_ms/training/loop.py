"""The training run: :func:`train` reads the checkpoints it starts from, joins the ranks, loads the data,
builds the model and its optimiser, then runs the steps (logging, validating, checkpointing)."""

from __future__ import annotations

import gc
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from .. import jsonlog
from ..checkpoint import load_checkpoint
from ..checkpoint import model_config as checkpoint_model_config
from ..clock import RunningClock
from ..model.polarnet import PolarNet, PolarNetConfig
from ..precision import Precision, choose
from ..task_facts import keeps_table_points
from . import distributed
from .checkpoints import check_continue, check_init, init_weights, resumed_config, save_checkpoint
from .config import TrainConfig, TrainError
from .data import Collate, StepSampler, WindowDataset, episodes_of, hold_out, load_data, validation_batches
from .loss import error_summary, polarnet_loss, prediction_errors
from .optim import lr_factor, make_optimizer


def forward(model, batch: dict, device) -> dict:
    geo = batch.get("geometry")
    return model(batch["fts"].to(device), batch["center"].to(device), batch["radius"].to(device),
                 batch["step_id"].to(device), batch["state"].to(device), batch["txt"].to(device),
                 batch["txt_mask"].to(device), None if geo is None else geo.to(device))


@torch.no_grad()
def validate(model, batches: dict[str, list[dict]], device, bf16: bool) -> dict:
    """Mean and median errors over the held-out keysteps, model in eval mode (running BN statistics):
    over all of them, and per task under ``per_task`` (a multi-task run's tasks err very differently)."""
    was_training = model.training
    model.eval()
    errors: dict[str, dict[str, torch.Tensor]] = {}
    for task, task_batches in batches.items():
        parts: dict[str, list[torch.Tensor]] = {}
        for batch in task_batches:
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = forward(model, batch, device)
            for k, v in prediction_errors(out, batch["target"].to(device)).items():
                parts.setdefault(k, []).append(v.cpu())
        errors[task] = {k: torch.cat(v) for k, v in parts.items()}
    model.train(was_training)
    pooled = {k: torch.cat([e[k] for e in errors.values()]) for k in next(iter(errors.values()))}
    metrics = error_summary(pooled)
    if len(errors) > 1:
        metrics["per_task"] = {task: error_summary(e) for task, e in errors.items()}
    return metrics


@dataclass
class Process:
    """This training process: its rank of ``world``, its device and its precision."""
    world: int
    rank: int
    device: torch.device
    precision: Precision


def train(cfg: TrainConfig, given: set[str] | None = None) -> dict:
    """Train; returns {"checkpoint": path of last.pt, ...}. ``given``: the fields set on the command line
    (None: those that differ from TrainConfig's defaults); with ``cfg.resume`` the run's own config is
    used and a given field that contradicts it is a TrainError (:func:`resumed_config`)."""
    from torch.utils.tensorboard import SummaryWriter

    out = Path(cfg.out)
    ckpt_path = out / "last.pt"
    cfg, resumed, init = _starting_points(cfg, given, ckpt_path)
    proc = _join(cfg)
    out.mkdir(parents=True, exist_ok=True)

    caches, val_caches, text = _load(cfg, proc)
    episodes, val_episodes = episodes_of(caches), episodes_of(val_caches)
    if proc.rank == 0:                                              # once the inputs are known to be good
        print(f"precision: {proc.precision}", file=sys.stderr, flush=True)
    if cfg.val_fraction > 0:
        episodes, held = hold_out(caches, cfg.val_fraction)
        val_episodes = val_episodes + held

    model_cfg = PolarNetConfig(in_channels=cfg.pointcloud().in_channels, width=cfg.width,
                               num_layers=cfg.num_layers, text_dim=next(iter(text.values())).shape[1],
                               collision_head=cfg.collision_head, rotation_bins=cfg.rotation_bins,
                               rotation_local=cfg.rotation_local)
    model, optimizer, scheduler, start = _model(cfg, model_cfg, proc, init, resumed, ckpt_path)

    collate = Collate(model_cfg if cfg.precompute_geometry else None)
    loader = torch.utils.data.DataLoader(
        WindowDataset(episodes, text, cfg.npoints, cfg.max_window),
        batch_sampler=StepSampler(len(episodes), cfg.batch_episodes, cfg.seed, proc.rank, proc.world, start,
                                  cfg.num_steps),
        collate_fn=collate, num_workers=cfg.num_workers, pin_memory=proc.device.type == "cuda",
        persistent_workers=False, generator=torch.Generator().manual_seed(cfg.seed))  # keeps the global RNG resumable
    task_of = {Path(cache): meta["task"] for cache, meta in caches + val_caches}
    val_batches: dict[str, list[dict]] = {}                         # task -> held-out batches, on rank 0
    if proc.rank == 0:
        for task in dict.fromkeys(task_of[Path(cache)] for cache, _ in val_episodes):
            held_out = [e for e in val_episodes if task_of[Path(e[0])] == task]
            val_batches[task] = validation_batches(held_out, text, cfg, model_cfg)
    writer = SummaryWriter(str(out / "tb")) if proc.rank == 0 else None
    tasks = [meta["task"] for _, meta in caches]
    keeps_table = {meta["task"]: keeps_table_points(meta["task"], meta.get("keeps_table_points")) for _, meta in caches}
    before = resumed or (init if cfg.init_continue else None) or {}   # time of the stages before this one

    step = _steps(cfg, proc, model, optimizer, scheduler, loader, val_batches, writer, start, before, out,
                  tasks, keeps_table)
    if writer is not None:
        writer.close()
    result = {"checkpoint": str(ckpt_path), "step": step, "precision": proc.precision.name,
              "precision_reason": proc.precision.reason, "world_size": proc.world,
              "rank": proc.rank}
    if proc.world > 1:
        result["ranks_in_sync"] = distributed.ranks_in_sync(model)
        # DDP's reducer holds the process group: destroyed after the group, its destructor can deadlock
        # on the group's lock (seen on gloo), so it goes first (the last step's outputs and loss went with
        # _steps's frame)
        del model
        gc.collect()
        distributed.barrier(proc.world)
        torch.distributed.destroy_process_group()
    return result


def _starting_points(cfg: TrainConfig, given: set[str] | None, ckpt_path: Path):
    """-> (the run's config, the checkpoint it resumes or None, the --init checkpoint or None). Checkpoints are
    read (tensors and plain data only) and checked before anything is written or built."""
    resumed = load_checkpoint(ckpt_path, training=True) if cfg.resume else None
    if resumed is not None:
        cfg = resumed_config(cfg, resumed, ckpt_path, given)
    init = load_checkpoint(cfg.init) if cfg.init and resumed is None else None
    if init is not None:
        check_init(cfg, init, cfg.init)
    if cfg.init_continue and resumed is None:   # a resumed run continues its own state, however it began
        check_continue(cfg, init, given)
    return cfg, resumed, init


def _join(cfg: TrainConfig) -> Process:
    """Choose the device, join the other ranks (torchrun), choose the precision, seed torch."""
    device = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if cfg.device == "auto" else cfg.device))
    world, rank, device = distributed.join(device)
    precision = choose(cfg.precision, device)                       # which, and why (printed, and in the result)
    torch.manual_seed(cfg.seed + rank)
    return Process(world, rank, device, precision)


def _load(cfg: TrainConfig, proc: Process):
    """:func:`load_data`: rank 0 builds the point-cloud and text caches; the other ranks wait, then read them."""
    if not cfg.datasets:
        raise TrainError("no --datasets given")
    if proc.rank == 0:
        caches, val_caches, text = load_data(cfg, build=True)
    distributed.barrier(proc.world)
    if proc.rank != 0:
        caches, val_caches, text = load_data(cfg, build=False)
    return caches, val_caches, text


def _model(cfg: TrainConfig, model_cfg: PolarNetConfig, proc: Process, init: dict | None, resumed: dict | None,
           ckpt_path: Path):
    """-> (model, DDP-wrapped with more than one rank; its optimizer; the learning-rate scheduler; the first
    step): fresh, from ``init``'s weights (``--init``, at its step with ``--init-continue``) or ``resumed``."""
    model = PolarNet(model_cfg).to(proc.device)
    optimizer = make_optimizer(model, cfg)
    start, rewarm_from = 0, None
    if init is not None:
        init_weights(model, init, cfg.init, asdict(model_cfg), cfg.text_encoder)
        if cfg.init_continue:
            start = rewarm_from = int(init["step"])
            for group in optimizer.param_groups:                        # what a scheduler mid-schedule needs
                group.setdefault("initial_lr", group["lr"])
    if resumed is not None:
        if asdict(checkpoint_model_config(resumed["model_config"])) != asdict(model_cfg):
            raise TrainError(f"checkpoint {ckpt_path} was trained with another model config")
        model.load_state_dict(resumed["model"])
        optimizer.load_state_dict(resumed["optimizer"])
        torch.set_rng_state(resumed["torch_rng"])
        start = resumed["step"]
    if proc.world > 1:
        if proc.device.type == "cuda":
            model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        model = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, cfg, rewarm_from),
                                                  last_epoch=start - 1)
    return model, optimizer, scheduler, start


def _steps(cfg: TrainConfig, proc: Process, model, optimizer, scheduler, loader, val_batches: dict[str, list[dict]],
           writer, start: int, before: dict, out: Path, tasks: list[str], keeps_table: dict[str, bool]) -> int:
    """Train from step ``start`` to the run's stop (``--stop-after``, ``--stop-after-hours`` or the schedule's
    end): log, validate and checkpoint on the way; -> the last step. ``before``: the checkpoint whose wall
    and paused time this run adds to ({} for none)."""
    from tqdm import tqdm

    device, bf16 = proc.device, proc.precision.bf16
    ckpt_path = out / "last.pt"
    val_every = cfg.val_every or cfg.save_every
    model.train()
    step = start
    stop = min(cfg.stop_after or cfg.num_steps, cfg.num_steps)  # the schedule still runs to num_steps
    if stop <= start:
        raise TrainError(f"--stop-after {cfg.stop_after}: the run is already at step {start}; give a later step "
                         f"(0 = at --num-steps {cfg.num_steps})")
    wall_before, paused_before = before.get("wall_s", 0.0), before.get("paused_s", 0.0)
    clock = RunningClock()
    for batch in tqdm(loader, total=stop - start, initial=0, desc="train", disable=proc.rank != 0):
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            output = forward(model, batch, device)
        loss, parts = polarnet_loss({k: v.float() for k, v in output.items()}, batch["target"].to(device),
                                    cfg.heatmap_loss, cfg.heatmap_sigma, cfg.position_loss)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        step += 1
        if cfg.stop_after_hours and distributed.agreed(clock.running_s() >= cfg.stop_after_hours * 3600, proc.world):
            stop = step                                                  # out of time: this step ends the run
        if writer is not None and (step % cfg.log_every == 0 or step == stop):
            writer.add_scalar("loss/total", loss.item(), step)
            for k, v in parts.items():
                writer.add_scalar(f"loss/{k}", v, step)
            writer.add_scalar("lr", scheduler.get_last_lr()[0], step)
            writer.add_scalar("grad_norm", float(grad_norm), step)
            writer.add_scalar("batch_keysteps", len(batch["target"]), step)
        if val_batches and (step % val_every == 0 or step == stop):
            metrics = validate(model, val_batches, device, bf16)
            for k, v in metrics.items():
                if k != "per_task":
                    writer.add_scalar(f"val/{k}", v, step)
            for task, task_metrics in metrics.get("per_task", {}).items():
                for k, v in task_metrics.items():
                    writer.add_scalar(f"val_{task}/{k}", v, step)
            with open(out / "val.jsonl", "a") as f:
                jsonlog.append_row(f, {"step": step, **metrics})
        if proc.rank == 0 and (step % cfg.save_every == 0 or step == stop):
            times = dict(wall_s=wall_before + clock.running_s(), paused_s=paused_before + clock.paused_s)
            save_checkpoint(ckpt_path, model, optimizer, step, cfg, tasks, cfg.text_encoder_path, **times,
                            keeps_table=keeps_table)
            if step % cfg.save_every == 0:
                save_checkpoint(out / f"step_{step}.pt", model, optimizer, step, cfg, tasks, cfg.text_encoder_path,
                                **times, keeps_table=keeps_table)
        if step == stop:
            break
    clock.close()
    return step
