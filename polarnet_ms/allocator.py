"""Run a CPU-heavy entry point under tcmalloc when the system has it.

PolarNet's training step allocates and frees tensors of 64-256 MB many times. glibc's malloc hands
each of those back to the kernel, so every step pays the page faults again (on this project's 2-core
machine about 40 % of a bf16 training step: 5.1 s with tcmalloc, 8.5-9.5 s without). tcmalloc keeps
the freed memory for reuse. It must be loaded before Python starts (``LD_PRELOAD``), so the command
re-executes itself once with it. ``scripts/setup.sh`` installs Debian's tcmalloc;
``POLARNET_ALLOCATOR=system`` turns this off.

The re-executed process also keeps what tcmalloc has freed (``TCMALLOC_RELEASE_RATE=0``: the step's buffers
are the same every step, so the peak stays mapped instead of being faulted in again) and asks PyTorch for
transparent huge pages on tensors of 2 MB and more (``THP_MEM_ALLOC_ENABLE=1``: 512x fewer page faults and
TLB misses where the kernel grants them on request, as Debian's default ``madvise`` mode does). Measured on
a 2-core AVX2 CPU, a 32-keystep training step: 23.6 s with tcmalloc alone, 21.0 s without release, 20.7 s
with huge pages, 18.7 s with both. A value already in the environment is kept.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

MEMORY_ENV = {"TCMALLOC_RELEASE_RATE": "0", "THP_MEM_ALLOC_ENABLE": "1"}   # defaults of the re-executed process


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
    env = {**MEMORY_ENV, **os.environ,
           "LD_PRELOAD": " ".join(filter(None, [lib, os.environ.get("LD_PRELOAD", "")]))}
    command = ["-m", module] if module else [sys.argv[0]]
    os.execve(sys.executable, [sys.executable, *command, *sys.argv[1:]], env)


def tcmalloc_loaded() -> bool:
    try:
        with open("/proc/self/maps") as maps:
            return "tcmalloc" in maps.read()
    except OSError:
        return False
