"""What a run ran: package versions, git commit, machine — written into every output."""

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
    return found


def provenance() -> dict:
    return dict(versions=versions(), git_commit=_git_commit(), python=platform.python_version(),
                machine=dict(platform=platform.platform(), cpus=os.cpu_count(), processor=platform.machine()))
