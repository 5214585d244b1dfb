"""A run's checkpoints as training uses them: writing one, the run config a ``--resume`` continues, and
the checks and weight loading of an ``--init`` start (the file format itself: polarnet_ms/checkpoint.py)."""

from __future__ import annotations

from dataclasses import asdict, fields
from pathlib import Path

import torch

from ..checkpoint import CHECKPOINT_SCHEMA, atomic_save
from ..checkpoint import model_config as checkpoint_model_config
from ..model.heads import RotationOpenHead
from ..model.polarnet import PolarNet, PolarNetConfig
from ..provenance import versions
from .config import RESUME_KEEPS_UNLESS_GIVEN, RESUME_MAY_CHANGE, TrainConfig, TrainError, flag

HEAD_INPUT_LAYER = "rotation.mlp.0"      # its first layer: the pooled features' columns, then the local ones
HEAD_OUTPUT_LAYER = "rotation.mlp.3"     # PolarNet's last rotation/open/collision layer (RotationOpenHead.output_rows)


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


def _same(name: str, a, b) -> bool:
    if name in ("datasets", "val_datasets", "init"):   # paths: the same directory however it is spelled
        a, b = ([a], [b]) if name == "init" else (a, b)
        return len(a) == len(b) and all(Path(x).resolve() == Path(y).resolve() for x, y in zip(a, b))
    return a == b


def _show(value) -> str:
    return " ".join(map(str, value)) if isinstance(value, list) else ("''" if value == "" else str(value))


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
    clash = [f"{flag(n)} {_show(getattr(cfg, n))} (the run: {_show(saved[n])})" for n in names
             if n in given and n not in RESUME_MAY_CHANGE and not _same(n, getattr(cfg, n), saved[n])]
    if clash:
        one = len(clash) == 1
        raise TrainError(f"--resume continues the run in {path.parent} as it was started, and "
                         f"{', '.join(clash)} {'contradicts' if one else 'contradict'} it: leave "
                         f"{'it' if one else 'them'} out (only "
                         f"{', '.join(flag(n) for n in RESUME_MAY_CHANGE if n not in ('out', 'resume'))} may change), "
                         f"or start a new run in another --out")
    # a stage's time budget and the schedule's end are the run's own (its preset's) unless the command line
    # gives others
    taken = [n for n in RESUME_MAY_CHANGE if n not in RESUME_KEEPS_UNLESS_GIVEN or n in given]
    resumed = TrainConfig(**{**saved, **{n: getattr(cfg, n) for n in taken}})
    if resumed.num_steps != saved["num_steps"] and resumed.num_steps <= int(ck["step"]):
        raise TrainError(f"--resume --num-steps {resumed.num_steps}: the run in {path.parent} is at step "
                         f"{ck['step']} already; give a schedule end after it, or leave --num-steps out")
    return resumed


def check_init(cfg: TrainConfig, ck: dict, path: str) -> None:
    """TrainError, before any cache is built, unless ``--init`` checkpoint ``ck`` is a model of this run's
    width, depth, point features and text encoder."""
    mc = ck["model_config"]
    clash = [f"{flag(k)} {mc[k]}" for k in ("width", "num_layers") if mc[k] != getattr(cfg, k)]
    if mc["in_channels"] != cfg.pointcloud().in_channels:
        clash.append(f"its point features ({mc['in_channels']} channels, this run {cfg.pointcloud().in_channels}: "
                     f"--use-rgb/--use-normal/--use-height)")
    if ck["text_encoder"]["name"] != cfg.text_encoder:
        clash.append(f"--text-encoder {ck['text_encoder']['name']}")
    if clash:
        raise TrainError(f"--init {path} is a model of another shape than this run's: pass {', '.join(clash)}, "
                         f"or another --init")


def check_continue(cfg: TrainConfig, ck: dict | None, given: set[str] | None = None) -> None:
    """TrainError unless ``--init-continue`` has an ``--init`` checkpoint whose schedule this run continues:
    its own length, or another one the command line names (``given`` holds --num-steps or --preset; None:
    ``cfg.num_steps`` differs from the default), and in either case one it has not reached."""
    if ck is None:
        raise TrainError("--init-continue continues an --init checkpoint's schedule: give --init CKPT "
                         "(with --resume the run directory's own state is used)")
    saved = ck.get("train_config") or {}
    named = (cfg.num_steps != TrainConfig().num_steps if given is None
             else bool({"num_steps", "preset"} & set(given)))
    if (saved.get("num_steps") != cfg.num_steps and not named) or int(ck.get("step", 0)) >= cfg.num_steps:
        raise TrainError(f"--init-continue: {cfg.init} is step {ck.get('step')} of a {saved.get('num_steps')}-step "
                         f"schedule; continue it with its --preset (or a --num-steps), which it must not have "
                         f"reached, or drop --init-continue to start a new schedule")


def init_weights(model: PolarNet, ck: dict, path: str, model_config: dict, text_encoder: str) -> None:
    """Load checkpoint ``ck``'s weights (read from ``path``: a run's checkpoint or an exported one, any
    float dtype) into ``model``; TrainError unless it was trained with the same model config and text
    encoder. The heads may differ: with or without the collision output, a quaternion or Euler bins, with
    or without the local rotation feature (its columns of the first layer keep their initialisation). The
    last layer's rows that mean the same (open, collision, a rotation of the same kind) are copied; the
    others keep their fresh initialisation."""
    theirs = asdict(PolarNetConfig.from_dict(ck["model_config"]))
    heads = {"collision_head": None, "rotation_bins": None, "rotation_local": None}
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
    first = f"{HEAD_INPUT_LAYER}.weight"           # with or without the local feature's columns (after the pooled)
    if weights[first].shape != own[first].shape:
        merged = own[first].clone()
        cols = min(merged.shape[1], weights[first].shape[1])
        merged[:, :cols] = weights[first][:, :cols]
        weights[first] = merged
    model.load_state_dict(weights)
