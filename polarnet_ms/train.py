"""Train PolarNet on keystep datasets (the official `polarnet/train_models.py` recipe).

    python -m polarnet_ms.train --datasets data/demos/close_jar [more task dirs] --out runs/x
    torchrun --nproc_per_node 4 -m polarnet_ms.train ...            (DDP, SyncBN)

A ``--datasets`` entry is a dataset directory (``DIR/<task>`` as demo_gen writes it; its point-cloud
cache is built on first use) or a ready cache directory (one holding meta.json). ``--val-datasets``
(or ``--val-fraction`` of each dataset's episodes, held out) are evaluated every ``--val-every`` steps:
position error (cm), rotation error (degrees) and open-state accuracy of the next-keystep prediction,
in TensorBoard (``OUT/tb``) and ``OUT/val.jsonl``. Checkpoints: ``OUT/last.pt`` and ``OUT/step_<N>.pt``
every ``--save-every`` steps.

Speed on CPU: bf16 autocast (``--precision auto``), the sampling/grouping indices computed by the
loader's worker processes (``--precompute-geometry``, ``--num-workers``), and tcmalloc when installed
(``polarnet_ms.allocator``).

One batch = ``batch_episodes`` episodes; each contributes a random contiguous window of at most
``max_window`` keysteps (the last keystep, the "stop observation", has no target and is dropped);
all keysteps are flattened into one batch. The episodes and every random choice of step s come from
``numpy.random.default_rng([seed, s])``: one global batch of ``batch_episodes x world size`` episodes
per step, split between the ranks, so a resumed run sees the same data as an unbroken one. ``--resume``
takes the run's config from its checkpoint (``python -m polarnet_ms.train --out OUT --resume``); a flag
that contradicts it is an error.

``--preset cpu2h`` is the CPU recipe of docs/RESULTS.md (a short schedule: 1,800 steps, 100 warm-up
steps, checkpoints and validation every 100); flags given explicitly override it.
"""

from __future__ import annotations

import argparse
import gc
import io
import json
import os
import sys
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import jsonlog
from .checkpoint import CHECKPOINT_SCHEMA, CheckpointError, atomic_save, load_checkpoint
from .checkpoint import model_config as checkpoint_model_config
from .clock import RunningClock
from .data.cache import CacheError, build_cache, cache_dir_for, load_episode, read_meta, read_text_table, text_cache
from .data.dataset import DatasetError, DemoDataset
from .data.episode import CAMERAS
from .data.pointcloud import PointCloudConfig, sample_points
from .model.geometry import build_geometry
from .model.heads import RotationOpenHead
from .model.polarnet import PolarNet, PolarNetConfig
from .model.rotation import euler_bins
from .model.text_encoder import TextEncoder, pad_tokens
from .precision import PRECISIONS, choose
from .provenance import versions
from .task_facts import keeps_table_points


class TrainError(Exception):
    """Bad input to training or to the policy; ``main`` prints it as one ``error:`` line."""


# Named CPU recipes, sized by wall budget at ~4.5 s per step on 2 cores (width 64, 8 episodes per step).
PRESETS = {"cpu2h": dict(num_steps=1800, warmup_steps=100, save_every=100, log_every=10),   # one task
           "cpu4h": dict(num_steps=3000, warmup_steps=100, save_every=100, log_every=10),   # several tasks
           # several tasks, starting from a single-task checkpoint (--init): RESULTS.md, multitask3
           "cpu4h-warm": dict(num_steps=1000, warmup_steps=100, save_every=100, log_every=10),
           # the 18 tasks, from multitask3.pt (--init), in stages of at most 2.4 h each (RESULTS.md, multitask18):
           # stage 1 --init checkpoints/multitask3.pt; stage k+1 --resume, or --init <stage k's export> --init-continue
           "mt18": dict(num_steps=3000, warmup_steps=100, save_every=100, log_every=10, val_every=300,
                        stop_after_hours=2.4)}


@dataclass
class TrainConfig:
    datasets: list[str] = field(default_factory=list)  # dataset or cache directories, one per task
    out: str = "runs/polarnet"
    cache_root: str = ""          # where dataset caches go ("" = inside each dataset dir)
    # point cloud (ablation switches of PointCloudConfig)
    cameras: list[str] = field(default_factory=lambda: list(CAMERAS))
    use_rgb: bool = True
    use_normal: bool = True
    use_height: bool = True
    origin: str = "gripper"
    remove_table: bool = True
    remove_background: bool = True
    npoints: int = 2048
    # model
    width: int = 64
    num_layers: int = 2
    text_encoder: str = "minilm"  # minilm | clip
    text_encoder_path: str = ""   # local dir or cached hub name ("" = the encoder's default)
    collision_head: bool = True   # also learn PerAct's ignore-collisions flag (the paper's head has none)
    rotation_bins: int = 0        # 0: regress the quaternion (the paper); 72: 5-degree Euler bins (PerAct)
    # optimisation
    num_steps: int = 100_000
    batch_episodes: int = 8
    max_window: int = 12
    lr: float = 5e-4
    warmup_steps: int = 2000
    weight_decay: float = 0.001
    grad_clip: float = 5.0
    seed: int = 2023
    # validation
    val_datasets: list[str] = field(default_factory=list)  # held-out dataset or cache directories
    val_fraction: float = 0.0     # or hold out this fraction of each dataset's episodes (its last ones)
    val_every: int = 0            # steps between validations (0 = at every checkpoint)
    # running
    device: str = "auto"          # auto | cpu | cuda
    precision: str = "auto"       # auto | fp32 | bf16 (autocast; auto = bf16 where the hardware has it)
    num_workers: int = 1          # loader worker processes (they also compute the geometry)
    precompute_geometry: bool = True  # FPS / ball query / 3-NN in the loader instead of the forward
    save_every: int = 2000
    log_every: int = 50
    stop_after: int = 0           # end this run (checkpoint saved) after this step; 0 = at num_steps
    init: str = ""                # start from this checkpoint's weights (optimizer and step start afresh)
    init_continue: bool = False   # with --init: continue the checkpoint's schedule at its step (a staged recipe)
    stop_after_hours: float = 0.0  # end this run (checkpoint saved) after this much training time; 0 = never
    resume: bool = False
    preset: str = ""  # "" | cpu2h | cpu4h | cpu4h-warm | mt18: a named recipe (PRESETS); explicit flags override it

    def pointcloud(self) -> PointCloudConfig:
        return PointCloudConfig(tuple(self.cameras), self.use_rgb, self.use_normal, self.use_height,
                                self.origin, self.remove_table, self.remove_background, npoints=self.npoints)


# ---------------------------------------------------------------------------------------------- data

def prepare_caches(dirs: list[str], cfg: TrainConfig, build: bool = True) -> list[tuple[Path, dict]]:
    """-> [(cache dir, meta)] per dataset or cache directory, building a dataset's cache when needed
    (``build=False``: another process builds it; only read)."""
    pc = cfg.pointcloud()
    out = []
    for d in dirs:
        d = Path(d)
        if (d / "meta.json").exists():
            cache = d
        elif not d.is_dir():
            raise TrainError(f"dataset {d} not found")
        else:
            cache = cache_dir_for(d, pc, cfg.cache_root or None)
            if build and not (cache / "meta.json").exists():
                ds = DemoDataset(d)
                build_cache(ds, ds.task, cache, pc, keeps_table_points(ds.task, ds.keeps_table_points))
        meta = read_meta(cache)
        built = dict(meta["pointcloud"], cameras=tuple(meta["pointcloud"]["cameras"]))
        if PointCloudConfig(**built).key() != pc.key():
            raise TrainError(f"cache {cache} was built with another point-cloud config")
        out.append((cache, meta))
    return out


class WindowDataset(torch.utils.data.Dataset):
    """Item (episode index, seed) -> one episode window as a list of keystep samples."""

    def __init__(self, episodes: list[tuple[Path, int]], text: dict[str, torch.Tensor], npoints: int, max_window: int):
        self.episodes, self.text, self.npoints, self.max_window = episodes, text, npoints, max_window

    def __len__(self):
        return len(self.episodes)

    def __getitem__(self, item):
        i, seed = item
        rng = np.random.default_rng(seed)
        ep = load_episode(*self.episodes[i])
        usable = len(ep["states"]) - 1                     # the stop observation has no target
        if usable < 1:
            raise CacheError(f"episode {self.episodes[i]} has fewer than 2 keysteps")
        start = int(rng.integers(0, max(usable - self.max_window, 0) + 1))
        instr = ep["info"]["instructions"]
        samples = []
        for t in range(start, min(start + self.max_window, usable)):
            fts = ep["fts"][ep["offsets"][t]:ep["offsets"][t + 1]]
            samples.append(dict(
                fts=torch.from_numpy(sample_points(fts, self.npoints, rng)),
                center=torch.from_numpy(ep["centers"][t]), radius=torch.tensor(ep["radii"][t]),
                step_id=torch.tensor(t), state=torch.from_numpy(ep["states"][t][:8]),  # (8,) gripper now
                target=torch.from_numpy(ep["states"][t + 1]),                        # (9,) next keystep
                txt=self.text[instr[int(rng.integers(len(instr)))]]))
        return samples


class Collate:
    """[episode windows] -> one flat batch of keysteps; optionally with precomputed Geometry."""

    def __init__(self, model_cfg: PolarNetConfig | None):
        self.model_cfg = model_cfg  # None: the model computes geometry itself

    def __call__(self, windows):
        ks = [s for w in windows for s in w]
        batch = {k: torch.stack([s[k] for s in ks]) for k in ("fts", "center", "radius", "step_id", "state", "target")}
        batch["txt"], batch["txt_mask"] = pad_tokens([s["txt"] for s in ks])
        if self.model_cfg is not None:
            c = self.model_cfg
            xyz = batch["fts"][..., :3].contiguous()
            batch["geometry"] = build_geometry(xyz, c.radius, c.radius_scaling, c.nsample)
        return batch


class StepSampler(torch.utils.data.Sampler):
    """Yields, for steps start..num_steps-1, this rank's part of the step's batch: [(episode index, seed)].

    Step s draws ``batch x world`` episodes from ``default_rng([seed, s])`` (a permutation, repeated when
    there are fewer episodes) and rank r takes the r-th slice, so the ranks see disjoint episodes."""

    def __init__(self, n: int, batch: int, seed: int, rank: int, world: int, start: int, num_steps: int):
        self.n, self.batch, self.seed, self.rank, self.world = n, batch, seed, rank, world
        self.start, self.num_steps = start, num_steps

    def __len__(self):
        return self.num_steps - self.start

    def __iter__(self):
        total = self.batch * self.world
        for step in range(self.start, self.num_steps):
            rng = np.random.default_rng([self.seed, step])
            eps = np.concatenate([rng.permutation(self.n) for _ in range(-(-total // self.n))])[:total]
            seeds = rng.integers(0, 2**62, size=total)
            part = slice(self.rank * self.batch, (self.rank + 1) * self.batch)
            yield [(int(e), int(s)) for e, s in zip(eps[part], seeds[part])]


def validation_batches(episodes: list[tuple[Path, int]], text: dict, cfg: TrainConfig, model_cfg: PolarNetConfig,
                       max_keysteps: int = 32) -> list[dict]:
    """Every keystep of every held-out episode (fixed point samples), as batches of <= max_keysteps."""
    data = WindowDataset(episodes, text, cfg.npoints, max_window=10_000)
    samples = [s for i in range(len(episodes)) for s in data[(i, cfg.seed + i)]]
    collate = Collate(model_cfg if cfg.precompute_geometry else None)
    return [collate([samples[i:i + max_keysteps]]) for i in range(0, len(samples), max_keysteps)]


def action_errors(pos: torch.Tensor, quat: torch.Tensor, opened: torch.Tensor, target: torch.Tensor,
                  ignore: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """pos (B, 3) m, quat (B, 4) xyzw, opened (B,) 0/1, target (B, 9) [xyz, quat, open, ignore_collisions],
    ignore (B,) 0/1 or None -> per keystep: position error (cm), rotation error (degrees, geodesic,
    sign-symmetric), open state correct (0/1), collision flag correct (0/1, with ``ignore``)."""
    err = (pos.float() - target[:, :3]).norm(dim=-1) * 100
    dot = (F.normalize(quat.float(), dim=-1) * F.normalize(target[:, 3:7], dim=-1)).sum(-1).abs().clamp(max=1.0)
    errors = {"pos_cm": err, "rot_deg": torch.rad2deg(2 * torch.acos(dot)),
              "open_acc": (opened.float() == target[:, 7]).float()}
    if ignore is not None:
        errors["collision_acc"] = (ignore.float() == target[:, 8]).float()
    return errors


def prediction_errors(out: dict, target: torch.Tensor) -> dict[str, torch.Tensor]:
    """:func:`action_errors` of the network's output (open, ignore collisions = positive logit)."""
    ignore = out["collision_logit"] > 0 if "collision_logit" in out else None
    return action_errors(out["pos"], out["quat"], out["open_logit"] > 0, target, ignore)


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


def error_summary(errs: dict[str, torch.Tensor]) -> dict[str, float]:
    summary = {"pos_cm_mean": float(errs["pos_cm"].mean()), "pos_cm_median": float(errs["pos_cm"].median()),
               "rot_deg_mean": float(errs["rot_deg"].mean()), "rot_deg_median": float(errs["rot_deg"].median()),
               "open_acc": float(errs["open_acc"].mean()), "keysteps": int(len(errs["pos_cm"]))}
    if "collision_acc" in errs:
        summary["collision_acc"] = float(errs["collision_acc"].mean())
    return summary


# ---------------------------------------------------------------------------------------------- model

def polarnet_loss(out: dict, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """target (B, 9) [xyz m, quat xyzw, open, ignore_collisions]: position MSE (m^2) + sign-symmetric
    quaternion MSE (or the Euler bins' cross-entropy) + open BCE (+ ignore-collisions BCE, weighted as the open
    state, with the collision head)."""
    pos = F.mse_loss(out["pos"], target[:, :3])
    q, q_gt = out["quat"], target[:, 3:7]
    if "rot_logits" in out:   # Euler bins: cross-entropy per angle, averaged over the three
        logits = out["rot_logits"]                                          # (B, 3, bins)
        rot = F.cross_entropy(logits.flatten(0, 1), euler_bins(q_gt, logits.shape[-1]).flatten())
    else:
        rot = torch.minimum(((q - q_gt) ** 2).mean(-1), ((q + q_gt) ** 2).mean(-1)).mean()
    opn = F.binary_cross_entropy_with_logits(out["open_logit"], target[:, 7])
    terms = {"pos": pos, "rot": rot, "open": opn}
    if "collision_logit" in out:
        terms["collision"] = F.binary_cross_entropy_with_logits(out["collision_logit"], target[:, 8])
    return sum(terms.values()), {k: v.item() for k, v in terms.items()}


def forward(model, batch: dict, device) -> dict:
    geo = batch.get("geometry")
    return model(batch["fts"].to(device), batch["center"].to(device), batch["radius"].to(device),
                 batch["step_id"].to(device), batch["state"].to(device), batch["txt"].to(device),
                 batch["txt_mask"].to(device), None if geo is None else geo.to(device))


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


def save_checkpoint(path: Path, model, optimizer, step: int, cfg: TrainConfig, tasks: list[str], text_path: str,
                    wall_s: float = 0.0, paused_s: float = 0.0, keeps_table: dict[str, bool] | None = None):
    """``wall_s``: training wall time up to this step, summed over resumed runs, without the time the
    process was stopped; ``paused_s``: that stopped time (seconds; polarnet_ms/clock.py); ``keeps_table``:
    each task's ``keeps_table_points`` (the policy's table rule; a task left out falls back to its class)."""
    raw = model.module if hasattr(model, "module") else model
    atomic_save({"schema": CHECKPOINT_SCHEMA, "step": step, "wall_s": wall_s, "paused_s": paused_s,
                 "model_config": asdict(raw.cfg),
                 "train_config": asdict(cfg), "pointcloud": asdict(cfg.pointcloud()), "tasks": tasks,
                 "keeps_table_points": dict(keeps_table or {}),
                 "text_encoder": {"name": cfg.text_encoder, "path": text_path},
                 "versions": versions(), "model": raw.state_dict(), "optimizer": optimizer.state_dict(),
                 "torch_rng": torch.get_rng_state()}, path)


# ---------------------------------------------------------------------------------------------- loop

def _distributed(device: torch.device) -> tuple[int, int, torch.device]:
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


def _barrier(world: int) -> None:
    if world > 1:
        torch.distributed.barrier()


def ranks_in_sync(model) -> bool:
    """True when every rank holds the same parameters (DDP keeps them identical; a check, not a fix)."""
    flat = torch.cat([p.detach().float().reshape(-1) for p in model.parameters()])
    lo, hi = flat.clone(), flat.clone()
    torch.distributed.all_reduce(lo, op=torch.distributed.ReduceOp.MIN)
    torch.distributed.all_reduce(hi, op=torch.distributed.ReduceOp.MAX)
    return bool(torch.equal(lo, hi))


def _episodes(caches: list[tuple[Path, dict]]) -> list[tuple[Path, int]]:
    return [(cache, i) for cache, meta in caches for i in range(meta["num_episodes"])]


def hold_out(caches: list[tuple[Path, dict]], fraction: float) -> tuple[list[tuple[Path, int]], list[tuple[Path, int]]]:
    """-> (training episodes, held-out episodes): the last ``fraction`` of each dataset's episodes (at least
    one each) held out, so that every task is validated; TrainError when a dataset would keep none."""
    train_eps, held_eps = [], []
    for cache, meta in caches:
        eps = _episodes([(cache, meta)])
        held = max(1, int(round(len(eps) * fraction)))
        if held >= len(eps):
            raise TrainError(f"--val-fraction {fraction} leaves no training episodes of {cache} ({len(eps)} "
                             f"episodes); give a smaller fraction or --val-datasets")
        train_eps += eps[:-held]
        held_eps += eps[-held:]
    return train_eps, held_eps


def _load_data(cfg: TrainConfig, build: bool):
    """-> (training caches, validation caches, {instruction: (L, D) token features}); ``build=False``
    only reads what another process built."""
    caches = prepare_caches(cfg.datasets, cfg, build)
    val_caches = prepare_caches(cfg.val_datasets, cfg, build)
    encoder = TextEncoder(cfg.text_encoder, cfg.text_encoder_path or None) if build else None
    text = {}
    for cache, meta in caches + val_caches:
        if build:
            strings = sorted({s for i in range(meta["num_episodes"])
                              for s in load_episode(cache, i)["info"]["instructions"]})
            text.update(text_cache(cache, encoder, strings))
        else:
            text.update(read_text_table(Path(cache) / f"text-{cfg.text_encoder}.pt"))
    return caches, val_caches, text


HEAD_OUTPUT_LAYER = "rotation.mlp.3"     # PolarNet's last rotation/open/collision layer (RotationOpenHead.output_rows)


def init_weights(model: PolarNet, ck: dict, path: str, model_config: dict, text_encoder: str) -> None:
    """Load checkpoint ``ck``'s weights (read from ``path``: a run's checkpoint or an exported one, any
    float dtype) into ``model``; TrainError unless it was trained with the same model config and text
    encoder. The heads may differ: with or without the collision output, a quaternion or Euler bins. The
    last layer's rows that mean the same (open, collision, a rotation of the same kind) are copied; the
    others keep their fresh initialisation."""
    theirs = asdict(PolarNetConfig.from_dict(ck["model_config"]))
    heads = {"collision_head": None, "rotation_bins": None}
    if {**theirs, **heads} != {**model_config, **heads}:
        raise TrainError(f"--init {path} has another model config than this run: give the same --width, "
                         f"--num-layers and point features")
    if ck["text_encoder"]["name"] != text_encoder:
        raise TrainError(f"--init {path} was trained with text encoder {ck['text_encoder']['name']}, "
                         f"this run uses {text_encoder}")
    weights = {k: v.float() for k, v in ck["model"].items()}
    own = model.state_dict()
    rows_of = RotationOpenHead.output_rows
    src = rows_of(theirs["rotation_bins"], theirs["collision_head"])
    dst = rows_of(model_config["rotation_bins"], model_config["collision_head"])
    if src != dst:
        shared = [k for k in dst if k in src and (k != "rotation" or src[k] == dst[k])]
        for name in (f"{HEAD_OUTPUT_LAYER}.weight", f"{HEAD_OUTPUT_LAYER}.bias"):
            merged = own[name].clone()
            for k in shared:
                merged[dst[k]] = weights[name][src[k]]
            weights[name] = merged
    model.load_state_dict(weights)


# A stage continued from an exported checkpoint (--init-continue) has no optimiser state: its learning rate
# ramps from 0 back to the schedule's over this many steps, as Adam's moments are rebuilt.
REWARM_STEPS = 20

# Fields a resumed run may take from the command line: where and how fast it runs, where it stops, what it
# logs. Everything else (data, model, schedule, seed, validation) is the run's own, from its checkpoint.
RESUME_MAY_CHANGE = ("out", "resume", "stop_after", "stop_after_hours", "device", "precision", "num_workers",
                     "precompute_geometry", "cache_root", "log_every")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _same(name: str, a, b) -> bool:
    if name in ("datasets", "val_datasets", "init"):   # paths: the same directory however it is spelled
        a, b = ([a], [b]) if name == "init" else (a, b)
        return len(a) == len(b) and all(Path(x).resolve() == Path(y).resolve() for x, y in zip(a, b))
    return a == b


def resumed_config(cfg: TrainConfig, ck: dict, path: Path, given: set[str] | None = None) -> TrainConfig:
    """The config of the run checkpoint ``ck`` (read from ``path``) belongs to, with the fields of
    RESUME_MAY_CHANGE taken from ``cfg``; TrainError when a field in ``given`` (the flags set on the command
    line; None: the fields of ``cfg`` that differ from the defaults) contradicts the run."""
    defaults = TrainConfig()
    names = [f.name for f in fields(TrainConfig)]
    saved = dict(ck["train_config"])
    unknown = sorted(set(saved) - set(names))
    if unknown:
        raise TrainError(f"{path} was written by another version of this code (its train_config has "
                         f"{', '.join(unknown)}); resume it with that version")
    model = asdict(checkpoint_model_config(ck["model_config"]))
    for name in names:   # older checkpoints lack newer fields: the value the model shows, else the default
        saved.setdefault(name, model.get(name, getattr(defaults, name)))
    if given is None:
        given = {n for n in names if getattr(cfg, n) != getattr(defaults, n)}
    clash = [f"{_flag(n)} {_show(getattr(cfg, n))} (the run: {_show(saved[n])})" for n in names
             if n in given and n not in RESUME_MAY_CHANGE and not _same(n, getattr(cfg, n), saved[n])]
    if clash:
        one = len(clash) == 1
        raise TrainError(f"--resume continues the run in {path.parent} as it was started, and "
                         f"{', '.join(clash)} {'contradicts' if one else 'contradict'} it: leave "
                         f"{'it' if one else 'them'} out (only "
                         f"{', '.join(_flag(n) for n in RESUME_MAY_CHANGE if n not in ('out', 'resume'))} may change), "
                         f"or start a new run in another --out")
    # a stage's time budget is the run's own (its preset's) unless the command line gives another
    taken = [n for n in RESUME_MAY_CHANGE if n != "stop_after_hours" or n in given]
    return TrainConfig(**{**saved, **{n: getattr(cfg, n) for n in taken}})


def _show(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, list) else ("''" if value == "" else str(value))


def check_continue(cfg: TrainConfig, ck: dict | None) -> None:
    """TrainError unless ``--init-continue`` has an ``--init`` checkpoint whose schedule this run continues."""
    if ck is None:
        raise TrainError("--init-continue continues an --init checkpoint's schedule: give --init CKPT "
                         "(with --resume the run directory's own state is used)")
    saved = ck.get("train_config") or {}
    if saved.get("num_steps") != cfg.num_steps or int(ck.get("step", 0)) >= cfg.num_steps:
        raise TrainError(f"--init-continue: {cfg.init} is step {ck.get('step')} of a {saved.get('num_steps')}-step "
                         f"schedule; continue it with the same --preset (or --num-steps), which it must not have "
                         f"reached, or drop --init-continue to start a new schedule")


def _agreed(flag: bool, world: int) -> bool:
    """``flag`` on any rank, on every rank (ranks must stop at the same step)."""
    if world == 1:
        return flag
    t = torch.tensor([float(flag)])
    torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
    return bool(t.item())


def check_init(cfg: TrainConfig, ck: dict, path: str) -> None:
    """TrainError, before any cache is built, unless ``--init`` checkpoint ``ck`` is a model of this run's
    width, depth, point features and text encoder."""
    mc = ck["model_config"]
    clash = [f"{_flag(k)} {mc[k]}" for k in ("width", "num_layers") if mc[k] != getattr(cfg, k)]
    if mc["in_channels"] != cfg.pointcloud().in_channels:
        clash.append(f"its point features ({mc['in_channels']} channels, this run {cfg.pointcloud().in_channels}: "
                     f"--use-rgb/--use-normal/--use-height)")
    if ck["text_encoder"]["name"] != cfg.text_encoder:
        clash.append(f"--text-encoder {ck['text_encoder']['name']}")
    if clash:
        raise TrainError(f"--init {path} is a model of another shape than this run's: pass {', '.join(clash)}, "
                         f"or another --init")


def train(cfg: TrainConfig, given: set[str] | None = None) -> dict:
    """Train; returns {"checkpoint": path of last.pt, ...}. ``given``: the fields set on the command line
    (None: those that differ from TrainConfig's defaults); with ``cfg.resume`` the run's own config is
    used and a given field that contradicts it is a TrainError (:func:`resumed_config`)."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    # checkpoints are read (tensors and plain data only) before anything is written or built
    out = Path(cfg.out)
    ckpt_path = out / "last.pt"
    resumed = load_checkpoint(ckpt_path, training=True) if cfg.resume else None
    if resumed is not None:
        cfg = resumed_config(cfg, resumed, ckpt_path, given)
    init = load_checkpoint(cfg.init) if cfg.init and resumed is None else None
    if init is not None:
        check_init(cfg, init, cfg.init)
    if cfg.init_continue:
        check_continue(cfg, init)

    device = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if cfg.device == "auto" else cfg.device))
    world, rank, device = _distributed(device)
    precision = choose(cfg.precision, device)                       # which, and why (printed, and in the result)
    bf16 = precision.bf16
    torch.manual_seed(cfg.seed + rank)
    out.mkdir(parents=True, exist_ok=True)

    # rank 0 builds the point-cloud and text caches; the other ranks wait, then read them
    if not cfg.datasets:
        raise TrainError("no --datasets given")
    if rank == 0:
        caches, val_caches, text = _load_data(cfg, build=True)
    _barrier(world)
    if rank != 0:
        caches, val_caches, text = _load_data(cfg, build=False)
    episodes, val_episodes = _episodes(caches), _episodes(val_caches)
    if rank == 0:                                                   # once the inputs are known to be good
        print(f"precision: {precision}", file=sys.stderr, flush=True)
    if cfg.val_fraction > 0:
        episodes, held = hold_out(caches, cfg.val_fraction)
        val_episodes = val_episodes + held

    model_cfg = PolarNetConfig(in_channels=cfg.pointcloud().in_channels, width=cfg.width,
                               num_layers=cfg.num_layers, text_dim=next(iter(text.values())).shape[1],
                               collision_head=cfg.collision_head, rotation_bins=cfg.rotation_bins)
    model = PolarNet(model_cfg).to(device)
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
    if world > 1:
        if device.type == "cuda":
            model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        model = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, cfg, rewarm_from),
                                                  last_epoch=start - 1)

    collate = Collate(model_cfg if cfg.precompute_geometry else None)
    loader = torch.utils.data.DataLoader(
        WindowDataset(episodes, text, cfg.npoints, cfg.max_window),
        batch_sampler=StepSampler(len(episodes), cfg.batch_episodes, cfg.seed, rank, world, start, cfg.num_steps),
        collate_fn=collate, num_workers=cfg.num_workers, pin_memory=device.type == "cuda",
        persistent_workers=False, generator=torch.Generator().manual_seed(cfg.seed))  # keeps the global RNG resumable
    task_of = {Path(cache): meta["task"] for cache, meta in caches + val_caches}
    val_batches: dict[str, list[dict]] = {}                         # task -> held-out batches, on rank 0
    if rank == 0:
        for task in dict.fromkeys(task_of[Path(cache)] for cache, _ in val_episodes):
            held_out = [e for e in val_episodes if task_of[Path(e[0])] == task]
            val_batches[task] = validation_batches(held_out, text, cfg, model_cfg)
    val_every = cfg.val_every or cfg.save_every
    writer = SummaryWriter(str(out / "tb")) if rank == 0 else None
    tasks = [meta["task"] for _, meta in caches]
    keeps_table = {meta["task"]: keeps_table_points(meta["task"], meta.get("keeps_table_points")) for _, meta in caches}
    model.train()
    step = start
    stop = min(cfg.stop_after or cfg.num_steps, cfg.num_steps)  # the schedule still runs to num_steps
    if stop <= start:
        raise TrainError(f"--stop-after {cfg.stop_after}: the run is already at step {start}; give a later step "
                         f"(0 = at --num-steps {cfg.num_steps})")
    before = resumed or (init if cfg.init_continue else None) or {}   # time of the stages before this one
    wall_before, paused_before = before.get("wall_s", 0.0), before.get("paused_s", 0.0)
    clock = RunningClock()
    for batch in tqdm(loader, total=stop - start, initial=0, desc="train", disable=rank != 0):
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            out_ = forward(model, batch, device)
        loss, parts = polarnet_loss({k: v.float() for k, v in out_.items()}, batch["target"].to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        step += 1
        if cfg.stop_after_hours and _agreed(clock.running_s() >= cfg.stop_after_hours * 3600, world):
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
        if rank == 0 and (step % cfg.save_every == 0 or step == stop):
            times = dict(wall_s=wall_before + clock.running_s(), paused_s=paused_before + clock.paused_s)
            save_checkpoint(ckpt_path, model, optimizer, step, cfg, tasks, cfg.text_encoder_path, **times,
                            keeps_table=keeps_table)
            if step % cfg.save_every == 0:
                save_checkpoint(out / f"step_{step}.pt", model, optimizer, step, cfg, tasks, cfg.text_encoder_path,
                                **times, keeps_table=keeps_table)
        if step == stop:
            break
    clock.close()
    if writer is not None:
        writer.close()
    result = {"checkpoint": str(ckpt_path), "step": step, "precision": precision.name,
              "precision_reason": precision.reason, "world_size": world,
              "rank": rank}
    if world > 1:
        result["ranks_in_sync"] = ranks_in_sync(model)
        # DDP's reducer holds the process group: destroyed after the group, its destructor can deadlock
        # on the group's lock (seen on gloo), so it goes first
        del model, out_, loss
        gc.collect()
        _barrier(world)
        torch.distributed.destroy_process_group()
    return result


def parse_args(argv: list[str] | None) -> TrainConfig:
    return parse_command(argv)[0]


def parse_command(argv: list[str] | None) -> tuple[TrainConfig, set[str]]:
    """-> (config, the fields given on the command line). A preset's values apply to the fields not given;
    argparse decides what was given (``--num-step 5``, an abbreviation, and ``--num-steps=5`` count)."""
    args = vars(_parser(defaults=True).parse_args(argv))
    given = set(vars(_parser(defaults=False).parse_args(argv)))
    if args["preset"]:
        for k, v in PRESETS[args["preset"]].items():
            if k not in given:
                args[k] = v
    return TrainConfig(**args), given


def _parser(defaults: bool) -> argparse.ArgumentParser:
    """The command line; ``defaults=False``: no defaults, so parse_args holds only the flags given."""
    p = argparse.ArgumentParser(prog="python -m polarnet_ms.train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in fields(TrainConfig):
        value = f.default_factory() if callable(f.default_factory) else f.default
        flag = "--" + f.name.replace("_", "-")
        kw = dict(help=FLAG_HELP.get(f.name, " "), default=value if defaults else argparse.SUPPRESS)
        if isinstance(value, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        elif isinstance(value, list):
            p.add_argument(flag, nargs="+", **kw)
        elif f.name == "precision":
            p.add_argument(flag, choices=PRECISIONS, **kw)
        elif f.name == "preset":
            p.add_argument(flag, choices=["", *PRESETS], **kw)
        else:
            p.add_argument(flag, type=type(value), **kw)
    return p


FLAG_HELP = {
    "datasets": "dataset directories (DIR/<task> from demo_gen) or point-cloud cache directories, one per task",
    "out": "run directory: last.pt, step_<N>.pt, tb/ (TensorBoard), val.jsonl",
    "cache_root": "where point-cloud caches are built ('' = inside each dataset directory)",
    "cameras": "cameras merged into the point cloud",
    "use_rgb": "colour features", "use_normal": "normal features", "use_height": "height-above-table feature",
    "origin": "point-cloud origin: gripper | center", "remove_table": "drop table points (except table tasks)",
    "remove_background": "crop to the workspace box", "npoints": "points sampled per keystep",
    "width": "PointNeXt width (64 = the paper's PointNeXt-S c64)", "num_layers": "fusion transformer layers",
    "collision_head": "also predict the ignore-collisions flag, trained like the open state",
    "rotation_bins": "0 = regress a quaternion (the paper's head); n = classify each Euler angle into n bins "
                     "(72 = 5 degrees, as PerAct and the reference code's discrete option)",
    "text_encoder": "minilm (offline default) | clip", "text_encoder_path": "local directory or cached hub name",
    "num_steps": "training steps (the schedule decays to zero at this step)",
    "batch_episodes": "episodes per step and rank; each gives a window of <= max-window keysteps",
    "max_window": "keysteps per episode window", "lr": "peak learning rate (AdamW)",
    "warmup_steps": "linear warm-up steps", "weight_decay": "AdamW weight decay (not on biases)",
    "grad_clip": "gradient-norm clip", "seed": "seed of the data order and of the initialisation",
    "val_datasets": "held-out dataset or cache directories, validated every --val-every steps",
    "val_fraction": "hold out this fraction of each dataset's episodes (its last ones) for validation instead",
    "val_every": "steps between validations (0 = at every checkpoint)",
    "device": "auto | cpu | cuda", "precision": "auto = bf16 autocast on CUDA and on CPUs with native bf16",
    "num_workers": "data-loader worker processes", "precompute_geometry": "sampling/grouping indices in the loader",
    "save_every": "steps between checkpoints (last.pt and step_<N>.pt)", "log_every": "steps between TensorBoard logs",
    "stop_after": "end this run after this step (checkpoint saved; the schedule is still num-steps long; "
                  "--resume goes on); 0 = at num-steps",
    "init": "start from this checkpoint's weights (a run's or an exported one; same model config); "
            "the optimizer, schedule and step start afresh; a resumed run keeps its own",
    "init_continue": "with --init: start at the checkpoint's step and wall time and continue its schedule (the "
                     "same --num-steps), the next stage of a staged recipe where the run directory is gone; the "
                     f"optimizer starts afresh, its learning rate ramped back over {REWARM_STEPS} steps",
    "stop_after_hours": "end this run (checkpoint saved) once it has trained this many hours (pauses left out); "
                        "a stage of a long recipe; 0 = no limit",
    "resume": "continue the run in OUT from OUT/last.pt with its own data, model and schedule (leave those flags "
              "out; one that contradicts the run is an error); only " + ", ".join(
                  _flag(n) for n in RESUME_MAY_CHANGE if n not in ("out", "resume")) + " may change",
    "preset": "named recipe: " + "; ".join(f"{k} = {v}" for k, v in PRESETS.items()),
}


def print_line(text: str) -> None:
    """One line in one write(2): under torchrun every rank shares stdout, and a pipe keeps a single write
    of up to PIPE_BUF (4 KiB) bytes whole, where print() may split it and interleave the ranks' lines."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, io.UnsupportedOperation):  # stdout replaced in-process (a notebook, capture)
        sys.stdout.write(text + "\n")
        return
    os.write(fd, (text + "\n").encode())


def main(argv: list[str] | None = None) -> int:
    from polarnet_ms.cli import run_command

    cfg, given = parse_command(argv)
    return run_command(lambda: print_line(json.dumps(train(cfg, given))),
                       (TrainError, CacheError, DatasetError, CheckpointError),
                       "the last checkpoint is kept; add --resume to go on from it")


def cli() -> int:
    """The command line (``python -m polarnet_ms.train``, ``polarnet-train``): under tcmalloc, then main()."""
    from polarnet_ms.allocator import reexec_with_tcmalloc

    reexec_with_tcmalloc("polarnet_ms.train")
    return main()


if __name__ == "__main__":
    sys.exit(cli())
