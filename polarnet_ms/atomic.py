"""Atomic file writes: a file is written under a temporary name beside it, then renamed over it, so a
reader (or a run resuming after a crash) finds the old file or the new one, never part of one.

The temporary name, ``.{name}.{pid}.tmp``, carries the process id: distributed ranks, data-loader
workers and simulator workers writing the same file never write into each other's temporary files.
It ends in ``.tmp``, so a writer that picks its format from the file name is told the format
(``savefig(format="png")``), and ``np.savez``, which appends ``.npz`` to other names, gets an open file.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield the temporary path to write ``path`` through; rename it onto ``path`` when the block ends
    normally, delete it when the block raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
