"""How the command-line entry points end: a known error is one ``error:`` line and exit status 2,
Ctrl-C says how to resume (status 130), nothing else is caught (a bug keeps its traceback). And the
check they make of an output directory before any work."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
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


def dataset_table_command(argv, description: str, row: Callable[[Path], dict], markdown: Callable[[list], str],
                          errors: tuple[type[BaseException], ...]) -> int:
    """``script DIR... [--json F]``: one ``row(DIR)`` per dataset directory, printed as ``markdown(rows)``
    (and written to F as JSON)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("datasets", nargs="+", help="dataset directories (DIR/<task> from demo_gen)")
    p.add_argument("--json", help="also write the rows to this JSON file")
    args = p.parse_args(argv)

    def body():
        rows = [row(Path(d)) for d in args.datasets]
        print(markdown(rows))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=1))

    return run_command(body, errors)


def check_output_dir(path: Path, error: type[Exception]) -> None:
    """Create ``path`` (with its parents) and write a file in it, so that a run that could not keep its results
    fails before any work: ``error`` (the command's known error) with a one-line message if it cannot."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise error(f"cannot write to {path} ({exc.strerror}); choose another --out") from None
