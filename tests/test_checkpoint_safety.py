"""Opening a checkpoint never runs code from it, and a file that is not one of ours is one error line.

Every command that opens a checkpoint (``eval.mtmv --ckpt``, ``train --init``, ``train --resume``,
``export --ckpt``) is given a foreign pickle, a file with missing keys, one with a weight of the wrong
shape and one whose weights are of another width than its config says: each ends with exit status 2 and
one ``error:`` line naming what is wrong, writes nothing, and runs nothing from the file.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from polarnet_ms import export, train
from polarnet_ms.checkpoint import CheckpointError, load_checkpoint
from polarnet_ms.data.cache import CacheError, read_text_table
from polarnet_ms.model import build_polarnet
from polarnet_ms.training.checkpoints import save_checkpoint
from polarnet_ms.training.config import TrainConfig
from polarnet_ms.training.optim import make_optimizer

ROOT = Path(__file__).resolve().parents[1]
WIDTH = 8


class RunsACommand:
    """Unpickling this (full pickle, ``weights_only=False``) runs ``touch <marker>``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def run_checkpoint(tmp: Path, width: int = WIDTH) -> dict:
    """A training checkpoint as save_checkpoint writes it (a real optimiser step taken), read back."""
    cfg = TrainConfig(width=width, num_layers=1, npoints=256, out=str(tmp))
    model = build_polarnet(width=width, num_layers=1)
    optimizer = make_optimizer(model, cfg)
    for p in model.parameters():
        p.grad = torch.ones_like(p)
    optimizer.step()
    path = tmp / f"valid-w{width}.pt"
    save_checkpoint(path, model, optimizer, 1, cfg, ["open_drawer"], "")
    return torch.load(path, weights_only=True)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """{kind: path}: a valid width-8 training checkpoint and the four malformed kinds; ``marker`` is the
    file the foreign pickle would create."""
    tmp = tmp_path_factory.mktemp("ckpts")
    valid = run_checkpoint(tmp)
    wide = run_checkpoint(tmp, width=16)
    out = {"valid": tmp / f"valid-w{WIDTH}.pt", "wide": tmp / "valid-w16.pt", "marker": tmp / "executed"}
    torch.save({"schema": 1, "model": {}, "payload": RunsACommand(out["marker"])}, tmp / "foreign.pt")
    torch.save({k: v for k, v in valid.items() if k != "tasks"}, tmp / "missing.pt")
    name = next(k for k, v in valid["model"].items() if v.dim() == 2)
    shapes = dict(valid, model={**valid["model"], name: valid["model"][name][:, :1].clone()})
    torch.save(shapes, tmp / "shapes.pt")
    torch.save(dict(wide, model=valid["model"]), tmp / "width.pt")   # width-8 weights, a width-16 config
    out.update({k: tmp / f"{k}.pt" for k in ("foreign", "missing", "shapes", "width")})
    return out


WHAT = {"foreign": "its pickle refers to posix.system", "missing": "lacks tasks",
        "shapes": "its weights do not match its model_config", "width": "holds the weights of a width-8 model"}


def one_error_line(err: str, expected: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("error:") and expected in lines[0], lines[0]
    assert "polarnet_ms.train" in lines[0] or "--width" in lines[0] or "--init" in lines[0], lines[0]  # what to pass


def test_the_foreign_pickle_is_armed_and_refused(files, tmp_path):
    """The same kind of file does run its command under full pickle; ours refuses it and runs nothing."""
    armed = tmp_path / "armed.pt"
    torch.save({"payload": RunsACommand(tmp_path / "ran")}, armed)
    torch.load(armed, weights_only=False)                  # what the code did before: the command ran
    assert (tmp_path / "ran").exists()
    with pytest.raises(CheckpointError, match="refers to posix.system"):
        load_checkpoint(files["foreign"])
    assert not files["marker"].exists()
    with pytest.raises(CacheError, match="cannot read"):  # a point-cloud cache's text table likewise
        read_text_table(files["foreign"])
    assert not files["marker"].exists()


def test_checkpoints_hold_only_tensors_and_plain_data(files, tmp_path):
    """A run's checkpoint and its export load with ``weights_only=True`` (no type registered) and pass
    every check; the export holds nothing but tensors and plain containers."""
    ck = load_checkpoint(files["valid"], training=True)
    assert ck["optimizer"]["state"] and ck["torch_rng"].dtype == torch.uint8
    export.export(files["valid"], tmp_path / "exported.pt")
    exported = torch.load(tmp_path / "exported.pt", weights_only=True)

    def plain(x) -> bool:
        if isinstance(x, dict):
            return all(isinstance(k, str) and plain(v) for k, v in x.items())
        if isinstance(x, (list, tuple)):
            return all(plain(v) for v in x)
        return x is None or isinstance(x, (str, int, float, bool, torch.Tensor))

    assert plain(exported) and exported["weights_only"] and "optimizer" not in exported
    load_checkpoint(tmp_path / "exported.pt")
    with pytest.raises(CheckpointError, match="exported one.*--init"):
        load_checkpoint(tmp_path / "exported.pt", training=True)


def _eval(path: Path, out: Path) -> int:
    from eval import mtmv

    return mtmv.main(["--ckpt", str(path), "--tasks", "open_drawer", "--episodes", "1", "--workers", "1",
                      "--out", str(out)])


@pytest.mark.parametrize("kind", list(WHAT))
def test_every_command_gives_one_line_and_writes_nothing(files, kind, tmp_path, capsys):
    bad = files[kind]
    assert _eval(bad, tmp_path / "eval") == 2
    one_error_line(capsys.readouterr().err, WHAT[kind])
    assert train.main(["--datasets", str(tmp_path / "none"), "--out", str(tmp_path / "init"), "--init", str(bad)]) == 2
    one_error_line(capsys.readouterr().err, WHAT[kind])
    run = tmp_path / "resume"
    run.mkdir()
    (run / "last.pt").write_bytes(bad.read_bytes())
    assert train.main(["--out", str(run), "--resume"]) == 2
    one_error_line(capsys.readouterr().err, WHAT[kind])
    assert export.main(["--ckpt", str(bad), "--out", str(tmp_path / "exported" / "x.pt")]) == 2
    one_error_line(capsys.readouterr().err, WHAT[kind])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resume"] and os.listdir(run) == ["last.pt"]
    assert not files["marker"].exists()


def test_a_checkpoint_of_another_width_names_the_flag(files, tmp_path, capsys):
    """A sound checkpoint of width 8 given to a width-16 run: --init says to pass --width 8, --resume
    says that --width 16 contradicts the run; before any data is read or anything written."""
    assert train.main(["--datasets", str(tmp_path / "none"), "--out", str(tmp_path / "init"), "--width", "16",
                       "--init", str(files["valid"])]) == 2
    one_error_line(capsys.readouterr().err, "pass --width 8")
    run = tmp_path / "resume"
    run.mkdir()
    (run / "last.pt").write_bytes(files["valid"].read_bytes())
    assert train.main(["--out", str(run), "--resume", "--width", "16"]) == 2
    one_error_line(capsys.readouterr().err, "--width 16 (the run: 8) contradicts it")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resume"] and os.listdir(run) == ["last.pt"]


@pytest.mark.parametrize("command", ["eval", "init", "resume", "export"])
def test_the_command_lines_refuse_a_foreign_pickle(files, command, tmp_path):
    """The real command lines, each in a fresh interpreter: exit status 2, one stderr line, nothing run."""
    bad = str(files["foreign"])
    run = tmp_path / "run"
    argv = {"eval": ["eval.mtmv", "--ckpt", bad, "--tasks", "open_drawer", "--episodes", "1", "--out", str(run)],
            "init": ["polarnet_ms.train", "--datasets", str(tmp_path / "none"), "--out", str(run), "--init", bad],
            "resume": ["polarnet_ms.train", "--out", str(run), "--resume"],
            "export": ["polarnet_ms.export", "--ckpt", bad, "--out", str(run / "x.pt")]}[command]
    if command == "resume":
        run.mkdir()
        (run / "last.pt").write_bytes(files["foreign"].read_bytes())
    proc = subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    one_error_line(proc.stderr, WHAT["foreign"])
    assert not files["marker"].exists()
    assert sorted(os.listdir(run)) == ["last.pt"] if command == "resume" else not run.exists()
