"""What a training step reads: the point-cloud and text caches of the datasets, episode windows
(WindowDataset), one global batch per step split between the ranks (StepSampler), flat keystep batches
(Collate), and the held-out episodes and their batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..data.cache import CacheError, build_cache, cache_dir_for, load_episode, read_meta, read_text_table, text_cache
from ..data.dataset import DemoDataset
from ..data.pointcloud import PointCloudConfig, sample_points
from ..model.geometry import build_geometry
from ..model.polarnet import PolarNetConfig
from ..model.text_encoder import TextEncoder, pad_tokens
from ..task_facts import keeps_table_points
from .config import TrainConfig, TrainError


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


def load_data(cfg: TrainConfig, build: bool):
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


def episodes_of(caches: list[tuple[Path, dict]]) -> list[tuple[Path, int]]:
    """-> [(cache dir, episode index)] of every episode of the caches."""
    return [(cache, i) for cache, meta in caches for i in range(meta["num_episodes"])]


def hold_out(caches: list[tuple[Path, dict]], fraction: float) -> tuple[list[tuple[Path, int]], list[tuple[Path, int]]]:
    """-> (training episodes, held-out episodes): the last ``fraction`` of each dataset's episodes (at least
    one each) held out, so that every task is validated; TrainError when a dataset would keep none."""
    train_eps, held_eps = [], []
    for cache, meta in caches:
        eps = episodes_of([(cache, meta)])
        held = max(1, int(round(len(eps) * fraction)))
        if held >= len(eps):
            raise TrainError(f"--val-fraction {fraction} leaves no training episodes of {cache} ({len(eps)} "
                             f"episodes); give a smaller fraction or --val-datasets")
        train_eps += eps[:-held]
        held_eps += eps[-held:]
    return train_eps, held_eps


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
