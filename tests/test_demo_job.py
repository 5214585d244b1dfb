"""`make demo` ends with the shipped checkpoint (a Makefile variable) beside expert and noop."""

import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_make_demo_evaluates_the_checkpoint_the_variable_names():
    def pipeline_command(*args, target="demo"):
        dry = subprocess.run(["make", "-n", target, *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        return next(shlex.split(c) for c in dry.splitlines() if "scripts/pipeline.py" in c)

    command = pipeline_command()
    assert command[command.index("--ckpt") + 1] == "checkpoints/multitask3.pt"
    command = pipeline_command("CKPT=checkpoints/multitask18.pt")
    assert command[command.index("--ckpt") + 1] == "checkpoints/multitask18.pt"
    assert "--shipped-only" not in command
    command = pipeline_command("CKPT=checkpoints/multitask18.pt", target="demo-shipped")
    assert "--shipped-only" in command and command[command.index("--ckpt") + 1] == "checkpoints/multitask18.pt"


def test_the_demo_job_refuses_a_missing_checkpoint_before_any_work(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "pipeline.py"), "--out", str(tmp_path / "p"),
                          "--ckpt", str(tmp_path / "none.pt")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and run.stderr.strip().count("\n") == 0
    assert "not found" in run.stderr and "--ckpt none" in run.stderr
    assert not (tmp_path / "p").exists()


def test_shipped_only_needs_a_checkpoint(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "pipeline.py"), "--out", str(tmp_path / "p"),
                          "--ckpt", "none", "--shipped-only"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and "--shipped-only needs a checkpoint" in run.stderr
    assert not (tmp_path / "p").exists()


def test_the_demo_job_reads_the_shipped_checkpoints_tasks():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import pipeline
    finally:
        sys.path.pop(0)
    assert pipeline.checkpoint_tasks(str(ROOT / "checkpoints" / "multitask3.pt")) == \
        ["open_drawer", "push_buttons", "turn_tap"]
