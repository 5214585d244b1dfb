"""Train PolarNet on keystep datasets (reference §3).

    python -m polarnet_ms.train --datasets data/demos/close_jar [more task dirs] --out runs/x
    torchrun --nproc_per_node 4 -m polarnet_ms.train ...            (DDP, SyncBN)

A ``--datasets`` entry is a dataset directory (``DIR/<task>`` as demo_gen writes it; its point-cloud
cache is built on first use) or a ready cache directory (one holding meta.json).

One batch = ``batch_episodes`` episodes; each contributes a random contiguous window of at most
``max_window`` keysteps (the last keystep, the "stop observation", has no target and is dropped);
all keysteps are flattened into one batch. The episodes and every random choice of step s come from
``numpy.random.default_rng([seed, rank, s])``, so a resumed run sees the same data as an unbroken one.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, fields
import json
import os
from pathlib import Path
import sys

import numpy as np
import torch
import torch.nn.functional as F

from .data.cache import CacheError, build_cache, cache_dir_for, load_episode, read_meta, text_cache
from .data.dataset import DatasetError, DemoDataset
from .data.pointcloud import PointCloudConfig, sample_points
from .model.pointnext import Geometry, build_geometry
from .model.polarnet import PolarNet, PolarNetConfig
from .model.text_encoder import TextEncoder, pad_tokens
from .provenance import versions

CHECKPOINT_SCHEMA = 1


class TrainError(Exception):
    """Bad input to training or to the policy; ``main`` prints it as one ``error:`` line."""


@dataclass
class TrainConfig:
    datasets: list[str] = field(default_factory=list)  # dataset or cache directories, one per task
    out: str = "runs/polarnet"
    cache_root: str = ""          # where dataset caches go ("" = inside each dataset dir)
    # point cloud (ablation switches of PointCloudConfig)
    cameras: list[str] = field(default_factory=lambda: ["left_shoulder", "right_shoulder", "wrist", "front"])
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
    # optimisation
    num_steps: int = 100_000
    batch_episodes: int = 8
    max_window: int = 12
    lr: float = 5e-4
    warmup_steps: int = 2000
    weight_decay: float = 0.001
    grad_clip: float = 5.0
    seed: int = 2023
    # running
    device: str = "auto"          # auto | cpu | cuda
    amp: bool = True              # bf16 autocast, CUDA only
    num_workers: int = 0
    precompute_geometry: bool = False  # FPS / ball query / 3-NN in the loader instead of the forward
    save_every: int = 2000
    log_every: int = 50
    resume: bool = False

    def pointcloud(self) -> PointCloudConfig:
        return PointCloudConfig(tuple(self.cameras), self.use_rgb, self.use_normal, self.use_height,
                                self.origin, self.remove_table, self.remove_background, npoints=self.npoints)


# ---------------------------------------------------------------------------------------------- data

def prepare_caches(cfg: TrainConfig) -> list[tuple[Path, dict]]:
    """-> [(cache dir, meta)] per --datasets entry, building a dataset's cache when needed."""
    pc = cfg.pointcloud()
    out = []
    for d in cfg.datasets:
        d = Path(d)
        if (d / "meta.json").exists():
            cache = d
        elif not d.is_dir():
            raise TrainError(f"dataset {d} not found")
        else:
            ds = DemoDataset(d)
            cache = cache_dir_for(d, pc, cfg.cache_root or None)
            if not (cache / "meta.json").exists():
                build_cache(ds, ds.task, cache, pc)
        meta = read_meta(cache)
        built = dict(meta["pointcloud"], cameras=tuple(meta["pointcloud"]["cameras"]))
        if PointCloudConfig(**built).key() != pc.key():
            raise TrainError(f"cache {cache} was built with another point-cloud config")
        out.append((cache, meta))
    if not out:
        raise TrainError("no --datasets given")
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
                step_id=torch.tensor(t), state=torch.from_numpy(ep["states"][t]),
                target=torch.from_numpy(ep["states"][t + 1]),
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
            batch["geometry"] = build_geometry(batch["fts"][..., :3].contiguous(), c.radius, c.radius_scaling, c.nsample)
        return batch


class StepSampler(torch.utils.data.Sampler):
    """Yields, for steps start..num_steps-1, the batch [(episode index, sample seed)] of that step."""

    def __init__(self, n: int, batch: int, seed: int, rank: int, start: int, num_steps: int):
        self.n, self.batch, self.seed, self.rank, self.start, self.num_steps = n, batch, seed, rank, start, num_steps

    def __len__(self):
        return self.num_steps - self.start

    def __iter__(self):
        for step in range(self.start, self.num_steps):
            rng = np.random.default_rng([self.seed, self.rank, step])
            eps = rng.choice(self.n, size=min(self.batch, self.n), replace=False)
            yield [(int(e), int(s)) for e, s in zip(eps, rng.integers(0, 2**62, size=len(eps)))]


# ---------------------------------------------------------------------------------------------- model

def polarnet_loss(out: dict, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """target (B, 8) [xyz m, quat xyzw, open]: position MSE (m^2) + sign-symmetric quaternion MSE + open BCE."""
    pos = F.mse_loss(out["pos"], target[:, :3])
    q, q_gt = out["quat"], target[:, 3:7]
    rot = torch.minimum(((q - q_gt) ** 2).mean(-1), ((q + q_gt) ** 2).mean(-1)).mean()
    opn = F.binary_cross_entropy_with_logits(out["open_logit"], target[:, 7])
    return pos + rot + opn, {"pos": pos.item(), "rot": rot.item(), "open": opn.item()}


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


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Linear warmup, then linear decay to num_steps, floored at 1e-5 (reference warmup_linear)."""
    if step < cfg.warmup_steps:
        return max(step / cfg.warmup_steps, 1e-5)
    return max((cfg.num_steps - step) / max(cfg.num_steps - cfg.warmup_steps, 1), 1e-5)


def save_checkpoint(path: Path, model, optimizer, step: int, cfg: TrainConfig, tasks: list[str], text_path: str):
    raw = model.module if hasattr(model, "module") else model
    state = {"schema": CHECKPOINT_SCHEMA, "step": step, "model_config": asdict(raw.cfg),
             "train_config": asdict(cfg), "pointcloud": asdict(cfg.pointcloud()), "tasks": tasks,
             "text_encoder": {"name": cfg.text_encoder, "path": text_path},
             "versions": versions(), "model": raw.state_dict(), "optimizer": optimizer.state_dict(),
             "torch_rng": torch.get_rng_state()}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict:
    """Read and check a checkpoint; TrainError on a missing, corrupt or incompatible file."""
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise TrainError(f"checkpoint {path} not found") from None
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise TrainError(f"cannot read checkpoint {path}: {type(e).__name__}") from None
    if not isinstance(ck, dict) or ck.get("schema") != CHECKPOINT_SCHEMA:
        found = ck.get("schema") if isinstance(ck, dict) else None
        raise TrainError(f"checkpoint {path} has schema {found}, this code reads {CHECKPOINT_SCHEMA}")
    return ck


# ---------------------------------------------------------------------------------------------- loop

def train(cfg: TrainConfig) -> Path:
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device("cuda" if cfg.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if cfg.device == "auto" else cfg.device))
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
    torch.manual_seed(cfg.seed + rank)

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    resumed = load_checkpoint(ckpt_path) if cfg.resume else None
    if cfg.resume and resumed["model_config"]["width"] != cfg.width:
        raise TrainError(f"checkpoint {ckpt_path} has width {resumed['model_config']['width']}, config {cfg.width}")

    caches = prepare_caches(cfg)
    encoder = TextEncoder(cfg.text_encoder, cfg.text_encoder_path or None)
    text, episodes = {}, []
    for cache, meta in caches:
        for i in range(meta["num_episodes"]):
            episodes.append((cache, i))
        strings = sorted({s for i in range(meta["num_episodes"]) for s in load_episode(cache, i)["info"]["instructions"]})
        text.update(text_cache(cache, encoder, strings))
    del encoder

    model_cfg = PolarNetConfig(in_channels=cfg.pointcloud().in_channels, width=cfg.width,
                               num_layers=cfg.num_layers, text_dim=next(iter(text.values())).shape[1])
    model = PolarNet(model_cfg).to(device)
    optimizer = make_optimizer(model, cfg)
    start = 0
    if resumed is not None:
        if resumed["model_config"] != asdict(model_cfg):
            raise TrainError(f"checkpoint {ckpt_path} was trained with another model config")
        model.load_state_dict(resumed["model"])
        optimizer.load_state_dict(resumed["optimizer"])
        torch.set_rng_state(resumed["torch_rng"])
        start = resumed["step"]
    if world > 1:
        if device.type == "cuda":
            model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        model = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, cfg), last_epoch=start - 1)

    loader = torch.utils.data.DataLoader(
        WindowDataset(episodes, text, cfg.npoints, cfg.max_window),
        batch_sampler=StepSampler(len(episodes), cfg.batch_episodes, cfg.seed, rank, start, cfg.num_steps),
        collate_fn=Collate(model_cfg if cfg.precompute_geometry else None), num_workers=cfg.num_workers,
        generator=torch.Generator().manual_seed(cfg.seed))  # keeps the global RNG (dropout) resumable
    writer = SummaryWriter(str(out / "tb")) if rank == 0 else None
    tasks = [meta["task"] for _, meta in caches]
    text_path = cfg.text_encoder_path
    amp = cfg.amp and device.type == "cuda"
    model.train()
    step = start
    for batch in tqdm(loader, total=cfg.num_steps - start, initial=0, desc="train", disable=rank != 0):
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=amp):
            out_ = forward(model, batch, device)
        loss, parts = polarnet_loss({k: v.float() for k, v in out_.items()}, batch["target"].to(device))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        scheduler.step()
        step += 1
        if writer is not None and (step % cfg.log_every == 0 or step == cfg.num_steps):
            writer.add_scalar("loss/total", loss.item(), step)
            for k, v in parts.items():
                writer.add_scalar(f"loss/{k}", v, step)
            writer.add_scalar("lr", scheduler.get_last_lr()[0], step)
            writer.add_scalar("grad_norm", float(grad_norm), step)
            writer.add_scalar("batch_keysteps", len(batch["target"]), step)
        if rank == 0 and (step % cfg.save_every == 0 or step == cfg.num_steps):
            save_checkpoint(ckpt_path, model, optimizer, step, cfg, tasks, text_path)
    if writer is not None:
        writer.close()
    if world > 1:
        torch.distributed.destroy_process_group()
    return ckpt_path


def parse_args(argv: list[str] | None) -> TrainConfig:
    p = argparse.ArgumentParser(prog="python -m polarnet_ms.train", description=__doc__.split("\n\n")[0])
    for f in fields(TrainConfig):
        default = f.default_factory() if callable(f.default_factory) else f.default
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif isinstance(default, list):
            p.add_argument(flag, nargs="+", default=default)
        else:
            p.add_argument(flag, type=type(default), default=default)
    return TrainConfig(**vars(p.parse_args(argv)))


def main(argv: list[str] | None = None) -> int:
    from polarnet_ms.cli import run_command

    cfg = parse_args(argv)
    return run_command(lambda: print(json.dumps({"checkpoint": str(train(cfg))})), (TrainError, CacheError, DatasetError),
                       "the last checkpoint is kept; add --resume to go on from it")


if __name__ == "__main__":
    sys.exit(main())
