"""Append-only JSON-lines logs (demo attempts, evaluation results) that survive a crash mid-write."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .atomic import atomic_path


def append_row(handle, row: dict) -> None:
    """Write one row and make it durable before returning (a resumed run trusts what it finds)."""
    handle.write(json.dumps(row) + "\n")
    handle.flush()
    os.fsync(handle.fileno())


def read_rows(path: Path) -> list[dict]:
    """Rows of a log; a torn last line (a crash mid-write) is dropped and the file rewritten without it."""
    path = Path(path)
    if not path.exists():
        return []
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    rows = []
    for line in lines:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    if len(rows) != len(lines):
        write_text(path, "".join(json.dumps(r) + "\n" for r in rows))
    return rows


def write_text(path: Path, text: str) -> None:
    """Write a file atomically (:func:`~polarnet_ms.atomic.atomic_path`): readers see the old or the new one."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, data) -> None:
    write_text(path, json.dumps(data, indent=1))
