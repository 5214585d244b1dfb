"""Preprocessed PolarNet data: one pass over a keystep dataset, reused by every training run.

Layout of a cache directory (default ``<dataset>/polarnet_cache/pc-<config key>/``):
  ep_000000.npz ...     one per episode, written atomically (polarnet_ms.atomic); present = done, so an
                        interrupted build resumes where it stopped
      fts     (sum_k N_k, C) float32  voxelised features of every keystep (before 2048-point sampling)
      offsets (K + 1,) int64          keystep k is fts[offsets[k]:offsets[k+1]]
      centers (K, 3) float32 m, radii (K,) float32 m
      states  (K, 9) float32          [tcp xyz m, quat xyzw, open, ignore_collisions] at each keystep
      info    json string             task, variation, seed, instructions
  meta.json             written last: version, task, episode count, point-cloud config
  text-<encoder>.pt     {instruction string: (L, D) float32 token features}, one entry per unique string
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from ..atomic import atomic_path
from ..jsonlog import write_json
from .episode import Episode
from .pointcloud import PointCloudConfig, process_keystep

CACHE_VERSION = 2  # 2: states gained the ignore-collisions flag


class CacheError(Exception):
    """A cache that cannot be used (missing, wrong version, other config); the message is one line."""


def cache_dir_for(dataset_dir: str | Path, cfg: PointCloudConfig, cache_root: str | Path | None = None) -> Path:
    dataset_dir = Path(dataset_dir)
    root = Path(cache_root) / dataset_dir.name if cache_root else dataset_dir / "polarnet_cache"
    return root / f"pc-{cfg.key()}"


def build_cache(episodes: Sequence[Episode], task: str, out: str | Path, cfg: PointCloudConfig,
                keep_table: bool = False) -> Path:
    """Preprocess every episode (skipping those already written) and write meta.json; ``keep_table``: the
    task's ``keeps_table_points``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for i in tqdm(range(len(episodes)), desc=f"point clouds {task}", unit="ep"):
        path = out / f"ep_{i:06d}.npz"
        if path.exists():
            continue
        ep = episodes[i]
        clouds = [process_keystep(k, keep_table, cfg) for k in ep.keysteps]
        arrays = dict(
            fts=np.concatenate([c.fts for c in clouds]),
            offsets=np.cumsum([0] + [len(c.fts) for c in clouds]).astype(np.int64),
            centers=np.stack([c.center for c in clouds]).astype(np.float32),
            radii=np.array([c.radius for c in clouds], dtype=np.float32),
            states=np.stack([k.state() for k in ep.keysteps]).astype(np.float32),
            info=np.array(json.dumps({"task": ep.task, "variation": ep.variation, "seed": ep.seed,
                                      "instructions": list(ep.instructions)})))
        with atomic_path(path) as tmp, tmp.open("wb") as f:
            np.savez(f, **arrays)
    meta = {"version": CACHE_VERSION, "task": task, "keeps_table_points": keep_table, "num_episodes": len(episodes),
            "pointcloud": asdict(cfg)}
    write_json(out / "meta.json", meta)
    return out


def read_meta(out: str | Path) -> dict:
    path = Path(out) / "meta.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise CacheError(f"no point-cloud cache at {out} (meta.json missing)") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise CacheError(f"corrupt cache metadata {path}") from None
    if meta.get("version") != CACHE_VERSION:
        raise CacheError(f"cache {out} has version {meta.get('version')}, expected {CACHE_VERSION}; "
                         "delete it to rebuild")
    return meta


def load_episode(out: str | Path, i: int) -> dict:
    """-> dict of the arrays of ep_<i>.npz, ``info`` decoded."""
    path = Path(out) / f"ep_{i:06d}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:  # arrays only: an object array is refused
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError) as e:
        raise CacheError(f"cannot read {path}: {e}") from None
    d["info"] = json.loads(str(d["info"]))
    return d


def read_text_table(path: str | Path) -> dict[str, torch.Tensor]:
    """A text-<encoder>.pt table, read as tensors and plain data only (nothing in the file runs)."""
    try:
        table = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a foreign pickle (UnpicklingError), a truncated file, ...
        raise CacheError(f"cannot read {path} ({type(e).__name__}): "
                         "delete it to encode the instructions again") from None
    if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in table.items()):
        raise CacheError(f"{path} is not a table of instruction features: delete it to encode the instructions again")
    return table


def text_cache(out: str | Path, encoder, strings: list[str]) -> dict[str, torch.Tensor]:
    """{string: (L, D)} for ``strings``, encoding only the ones not yet in text-<encoder>.pt."""
    path = Path(out) / f"text-{encoder.name}.pt"
    table = read_text_table(path) if path.exists() else {}
    missing = sorted(set(strings) - set(table))
    for s in tqdm(missing, desc="instructions", unit="str", disable=not missing):
        table[s] = encoder.one(s)
    if missing:
        with atomic_path(path) as tmp, tmp.open("wb") as f:
            torch.save(table, f)
    return table
