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
that contradicts it is an error, except those of RESUME_MAY_CHANGE (``--num-steps`` among them: a longer
or shorter schedule the run has not reached; the learning rate follows it from the next step).

``--preset cpu2h`` is the CPU recipe of docs/RESULTS.md (a short schedule: 1,800 steps, 100 warm-up
steps, checkpoints and validation every 100); flags given explicitly override it.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
from dataclasses import fields

from ..checkpoint import CheckpointError
from ..data.cache import CacheError
from ..data.dataset import DatasetError
from ..precision import PRECISIONS
from .config import PRESETS, TrainConfig, TrainError, flag
from .loop import train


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
    if min(args["heatmap_loss"], args["position_loss"]) < 0 or args["heatmap_sigma"] <= 0:
        _parser(defaults=True).error("--heatmap-loss and --position-loss take weights >= 0 and --heatmap-sigma a "
                                     "length > 0 (metres)")
    return TrainConfig(**args), given


def _parser(defaults: bool) -> argparse.ArgumentParser:
    """The command line, one flag per TrainConfig field (its help: the field's ``metadata["help"]``);
    ``defaults=False``: no defaults, so parse_args holds only the flags given."""
    p = argparse.ArgumentParser(prog="python -m polarnet_ms.train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in fields(TrainConfig):
        value = f.default_factory() if callable(f.default_factory) else f.default
        kw = dict(help=f.metadata.get("help", " "), default=value if defaults else argparse.SUPPRESS)
        if isinstance(value, bool):
            p.add_argument(flag(f.name), action=argparse.BooleanOptionalAction, **kw)
        elif isinstance(value, list):
            p.add_argument(flag(f.name), nargs="+", **kw)
        elif f.name == "precision":
            p.add_argument(flag(f.name), choices=PRECISIONS, **kw)
        elif f.name == "preset":
            p.add_argument(flag(f.name), choices=["", *PRESETS], **kw)
        else:
            p.add_argument(flag(f.name), type=type(value), **kw)
    return p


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
