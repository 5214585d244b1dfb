"""Procedural meshes as files SAPIEN can load, written once into the cache directory.

SAPIEN builds visual and convex collision shapes from mesh files; a task's generated geometry
(trimesh) is exported here, content-keyed by ``name``, under ``POLARNET_MS_CACHE`` (default
``~/.cache/polarnet_ms``). Writes are atomic, so parallel workers may race on the same file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from polarnet_ms.atomic import atomic_path


def cache_root() -> Path:
    return Path(os.environ.get("POLARNET_MS_CACHE", Path.home() / ".cache" / "polarnet_ms"))


def cached_mesh_file(name: str, make: Callable[[], "trimesh.Trimesh"]) -> str:  # noqa: F821
    """The path of ``meshes/<name>`` (e.g. ``"unit_icosphere_v1.obj"``), exporting ``make()`` on
    first use. ``name`` must change whenever ``make`` would produce different geometry."""
    path = cache_root() / "meshes" / name
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:  # concurrent workers write the same bytes
            make().export(tmp, file_type=path.suffix[1:])
    return str(path)
