"""How the command-line entry points end: a known error is one ``error:`` line and exit status 2,
Ctrl-C says how to resume (status 130), nothing else is caught (a bug keeps its traceback)."""

from __future__ import annotations

import sys
from typing import Callable


def run_command(body: Callable[[], object], errors: tuple[type[BaseException], ...], resume_hint: str = "") -> int:
    """Run ``body()``; return the process exit status."""
    try:
        body()
    except errors as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: {resume_hint}" if resume_hint else "interrupted", file=sys.stderr)
        return 130
    return 0
