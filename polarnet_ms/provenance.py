"""What a run ran: package versions, the torch build, git commit, machine — written into every output
(demo_gen's summary.json, eval.mtmv's report.json, the benchmarks; checkpoints keep ``versions()``)."""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("polarnet-ms", "mani-skill", "sapien", "torch", "numpy", "gymnasium", "coal", "toppra", "open3d", "h5py")


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict:
    found = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    build = torch_build()  # "+cpu" in the version marks PyTorch's CPU wheel; this says it for any build
    found["torch-cuda"] = None if build is None else (build["cuda"] or "none (CPU-only build)")
    return found


def torch_build() -> dict | None:
    """Which torch build ran: ``version`` as torch states it (``2.13.0+cpu`` for PyTorch's CPU wheel, no
    suffix for PyPI's CUDA build), the CUDA version it was built for (None: a CPU-only build), whether a
    GPU was usable, and the CPU instruction set its kernels dispatch to (``AVX2``, ``AVX512``, ...)."""
    try:
        import torch
    except ImportError:
        return None
    capability = getattr(getattr(torch.backends, "cpu", None), "get_cpu_capability", lambda: None)()
    return dict(version=torch.__version__, cuda=torch.version.cuda, cuda_available=torch.cuda.is_available(),
                cpu_capability=capability)


def provenance() -> dict:
    return dict(versions=versions(), torch=torch_build(), git_commit=_git_commit(), python=platform.python_version(),
                machine=dict(platform=platform.platform(), cpus=os.cpu_count(), processor=platform.machine()))
