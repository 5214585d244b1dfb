"""Run a CPU-heavy entry point under tcmalloc when the system has it.

PolarNet's training step allocates and frees tensors of 64-256 MB many times. glibc's malloc hands
each of those back to the kernel, so every step pays the page faults again (on this project's 2-core
machine about 40 % of a bf16 training step: 5.1 s with tcmalloc, 8.5-9.5 s without). tcmalloc keeps
the freed memory for reuse. It must be loaded before Python starts (``LD_PRELOAD``), so the command
re-executes itself once with it. ``scripts/setup.sh`` installs Debian's tcmalloc;
``POLARNET_ALLOCATOR=system`` turns this off.
"""

from __future__ import annotations

import ctypes.util
import os
import sys


def tcmalloc_library() -> str | None:
    return ctypes.util.find_library("tcmalloc_minimal") or ctypes.util.find_library("tcmalloc")


def reexec_with_tcmalloc(module: str | None = None) -> None:
    """Replace this process with the same command (``python -m module ...`` or ``python script ...``)
    under tcmalloc, if it is available and not yet loaded; otherwise return and go on as is."""
    if os.environ.get("POLARNET_ALLOCATOR", "tcmalloc") != "tcmalloc" or "tcmalloc" in os.environ.get("LD_PRELOAD", ""):
        return
    lib = tcmalloc_library()
    if lib is None or not sys.platform.startswith("linux"):
        return
    env = dict(os.environ, LD_PRELOAD=" ".join(filter(None, [lib, os.environ.get("LD_PRELOAD", "")])))
    command = ["-m", module] if module else [sys.argv[0]]
    os.execve(sys.executable, [sys.executable, *command, *sys.argv[1:]], env)


def tcmalloc_loaded() -> bool:
    try:
        with open("/proc/self/maps") as maps:
            return "tcmalloc" in maps.read()
    except OSError:
        return False
