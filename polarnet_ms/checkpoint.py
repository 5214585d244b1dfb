"""PolarNet checkpoints: the one place that writes and reads them (training, the policy, the evaluator).

Two kinds, one schema:
- a training checkpoint (``OUT/last.pt``, ``OUT/step_<N>.pt``): model and optimiser state, RNG state,
  step, every config, package versions — what ``--resume`` needs;
- an exported checkpoint (``python -m polarnet_ms.export``): the model weights only, in half
  precision, with the configs and provenance a policy needs (``"weights_only": True``).
Writes are atomic (:func:`polarnet_ms.atomic.atomic_path`: a per-process temporary name, then rename), so an
interrupted save keeps the old file and ranks of a distributed run never write into each other's temporary files.

Opening a checkpoint never runs code from it. Both kinds hold only tensors and plain data (dicts, lists,
tuples, strings, numbers; configs as dicts, the optimiser state as ``state_dict()``, the RNG state as a
uint8 tensor), and :func:`load_checkpoint` reads them with ``torch.load(weights_only=True)``, whose
unpickler builds nothing else: a pickle that refers to any other Python object (``os.system``, a class of
ours) is refused before anything in it runs. The file is then checked against this code — schema, keys,
types, and every weight's name and shape against the model its ``model_config`` describes — so a file
that is not one of our checkpoints is one :class:`CheckpointError` line, never a traceback later on.
"""

from __future__ import annotations

import pickle
import re
import warnings
from pathlib import Path

import torch

from .atomic import atomic_path

CHECKPOINT_SCHEMA = 1
WRITERS = ("pass a checkpoint written by `python -m polarnet_ms.train` (OUT/last.pt, OUT/step_<N>.pt) "
           "or `python -m polarnet_ms.export`")
MODEL_KEYS = {"model_config": dict, "pointcloud": dict, "tasks": list, "text_encoder": dict, "model": dict}
TRAINING_KEYS = {"step": int, "train_config": dict, "optimizer": dict, "torch_rng": torch.Tensor}
WIDTHS = (8, 16, 24, 32, 48, 64, 96, 128, 192, 256)   # tried to name the width a file's weights have


class CheckpointError(Exception):
    """A checkpoint that is missing, unreadable or incompatible; the message is one line."""


def atomic_save(obj, path: Path) -> None:
    """``torch.save(obj, path)``, atomically."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def read_safely(path: str | Path) -> object:
    """``torch.load(path, weights_only=True)`` on the CPU: tensors and plain data only, nothing executed;
    CheckpointError (one line) on a missing, foreign or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found" + (" (a directory)" if path.is_dir() else ""))
    try:
        with warnings.catch_warnings():   # torch warns about pickle protocols on stderr; the error says enough
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        refused = re.search(r"GLOBAL (\S+)", str(e))
        if refused:
            raise CheckpointError(f"checkpoint {path} is not a polarnet-ms checkpoint: its pickle refers to "
                                  f"{refused.group(1)}, and only tensors and plain data are read (nothing in the "
                                  f"file was run); {WRITERS}") from None
        raise CheckpointError(f"cannot read checkpoint {path}: not a torch.save file of tensors and plain data; "
                              f"{WRITERS}") from None
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise CheckpointError(f"cannot read checkpoint {path} ({type(e).__name__}: truncated or not a torch.save "
                              f"file); {WRITERS}") from None


def load_checkpoint(path: str | Path, training: bool = False) -> dict:
    """Read and check a checkpoint (``training=True``: one ``--resume`` can continue, with optimiser and
    RNG state); CheckpointError on a missing, foreign, corrupt or incompatible file."""
    ck = read_safely(path)
    if not isinstance(ck, dict) or ck.get("schema") != CHECKPOINT_SCHEMA:
        found = ck.get("schema") if isinstance(ck, dict) else None
        what = f"schema {found}" if isinstance(ck, dict) else f"a {type(ck).__name__}, not a dict with schema"
        raise CheckpointError(f"checkpoint {path} has {what}, this code reads {CHECKPOINT_SCHEMA}; {WRITERS}")
    if training and ck.get("weights_only"):
        raise CheckpointError(f"checkpoint {path} is an exported one (weights only, no optimiser state): a run "
                              f"cannot resume from it; start one from its weights with --init {path}")
    check_keys(ck, path, {**MODEL_KEYS, **(TRAINING_KEYS if training else {})})
    check_model(ck, path)
    return ck


def check_keys(ck: dict, path, required: dict[str, type]) -> None:
    missing = [k for k in required if k not in ck]
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks {', '.join(missing)}: it is not a polarnet-ms checkpoint "
                              f"(or is cut short); {WRITERS}")
    wrong = [f"{k} is a {type(ck[k]).__name__}" for k, t in required.items()
             if not isinstance(ck[k], t) or (t is int and isinstance(ck[k], bool))]
    if not all(isinstance(t, str) for t in ck["tasks"]) or not ck["tasks"]:
        wrong.append("tasks is not a list of task names")
    table = ck.get("keeps_table_points", {})  # absent in checkpoints written before it was recorded
    if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, bool) for k, v in table.items()):
        wrong.append("keeps_table_points is not a dict of task name -> bool")
    if not all(isinstance(ck["text_encoder"].get(k), str) for k in ("name", "path")):
        wrong.append("text_encoder lacks name/path")
    if not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in ck["model"].items()):
        wrong.append("model is not a dict of tensors")
    if wrong:
        raise CheckpointError(f"checkpoint {path} is malformed ({'; '.join(wrong)}); {WRITERS}")


def model_config(d: dict):
    """The PolarNetConfig a checkpoint's ``model_config`` dict describes (older checkpoints lack newer fields)."""
    from .model.polarnet import PolarNetConfig

    build = getattr(PolarNetConfig, "from_dict", None) or (lambda kw: PolarNetConfig(**kw))
    return build(d)


def expected_shapes(d: dict) -> dict[str, tuple]:
    """{weight name: shape} of the model ``model_config`` dict ``d`` describes (built on the meta device:
    no memory, no initialisation)."""
    from .model.polarnet import PolarNet

    with torch.device("meta"):
        model = PolarNet(model_config(d))
    return {k: tuple(v.shape) for k, v in model.state_dict().items()}


def check_model(ck: dict, path) -> None:
    """CheckpointError unless the weights are exactly those of the model ``ck["model_config"]`` describes."""
    try:
        cfg = model_config(ck["model_config"])
    except TypeError as e:
        raise CheckpointError(f"checkpoint {path} has a model_config this code does not know "
                              f"({str(e).splitlines()[0]}); {WRITERS}") from None
    from .data.pointcloud import PointCloudConfig

    try:
        PointCloudConfig(**ck["pointcloud"])
    except TypeError as e:
        raise CheckpointError(f"checkpoint {path} has a point-cloud config this code does not know "
                              f"({str(e).splitlines()[0]}); {WRITERS}") from None
    try:
        want = expected_shapes(ck["model_config"])
    except Exception as e:  # a config no model can be built from (a zero or negative size, ...)
        raise CheckpointError(f"checkpoint {path} has an unusable model_config ({type(e).__name__}); "
                              f"{WRITERS}") from None
    have = {k: tuple(v.shape) for k, v in ck["model"].items()}
    if have == want:
        return
    for width in WIDTHS:   # a model of another width under this config: say so
        if width != cfg.width and have == _shapes_or_none(dict(ck["model_config"], width=width)):
            raise CheckpointError(f"checkpoint {path} holds the weights of a width-{width} model but its "
                                  f"model_config says width {cfg.width}: it was not written by this project's "
                                  f"training or export; {WRITERS}")
    missing, extra = sorted(set(want) - set(have)), sorted(set(have) - set(want))
    shaped = [k for k in sorted(set(want) & set(have)) if want[k] != have[k]]
    parts = []
    if missing:
        parts.append(f"{len(missing)} missing (first {missing[0]})")
    if extra:
        parts.append(f"{len(extra)} unknown (first {extra[0]})")
    if shaped:
        parts.append(f"{len(shaped)} of another shape (first {shaped[0]}: {list(have[shaped[0]])}, expected "
                     f"{list(want[shaped[0]])})")
    raise CheckpointError(f"checkpoint {path}: its weights do not match its model_config (width {cfg.width}, "
                          f"{cfg.num_layers} layers), weights {'; '.join(parts)}; {WRITERS}")


def _shapes_or_none(d: dict) -> dict | None:
    try:
        return expected_shapes(d)
    except Exception:
        return None
