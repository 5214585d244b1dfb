"""A Panda whose *visual* meshes are decimated ~10x (kinematics and collision meshes untouched).

CPU rendering cost is set by triangle count: the stock visuals (135 k triangles) make a 4-camera
capture take ~110 ms on lavapipe, the decimated ones ~19 ms. The meshes are generated once,
deterministically, from the meshes mani-skill ships, into a cache directory (``POLARNET_MS_CACHE``,
default ``~/.cache/polarnet_ms``); nothing is downloaded.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
from mani_skill import PACKAGE_ASSET_DIR
from mani_skill.agents.registration import register_agent
from mani_skill.agents.robots.panda.panda import Panda

from .meshes import cache_root

DECIMATION_RATIO = 0.1
MIN_TRIANGLES = 150
CACHE_VERSION = "v1"
STOCK_DIR = Path(PACKAGE_ASSET_DIR) / "robots" / "panda"


def cache_dir() -> Path:
    return cache_root() / f"panda_lowpoly_{CACHE_VERSION}_r{DECIMATION_RATIO}"


def _decimate_parts(glb: Path, out_dir: Path) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Write one decimated .obj per coloured part of ``glb``; return (file name, rgba) per part."""
    import open3d as o3d
    import trimesh

    parts = []
    for i, geom in enumerate(trimesh.load(glb, force="scene").dump()):
        geom.merge_vertices()  # the glb splits vertices at seams; decimating that punches holes
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(geom.vertices),
                                         o3d.utility.Vector3iVector(geom.faces))
        target = max(MIN_TRIANGLES, int(len(geom.faces) * DECIMATION_RATIO))
        if len(geom.faces) > target:
            mesh = mesh.simplify_quadric_decimation(target_number_of_triangles=target)
        low = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles), process=True)
        low.fix_normals()
        name = f"{glb.stem}_{i}.obj"
        low.export(out_dir / name)
        material = getattr(geom.visual, "material", None)
        base = getattr(material, "baseColorFactor", None)
        rgba = np.asarray(base if base is not None else [200, 200, 200, 255], dtype=float) / 255.0
        parts.append((name, tuple(float(c) for c in rgba)))
    return parts


def _visual_block(parts, mesh_dir: Path) -> str:
    return "".join(
        f'<visual><geometry><mesh filename="{mesh_dir / name}"/></geometry>'
        f'<material name="{name}"><color rgba="{r:.4f} {g:.4f} {b:.4f} {a:.4f}"/></material></visual>'
        for name, (r, g, b, a) in parts)


def build_lowpoly_urdf() -> Path:
    """Generate (once) and return the path of the low-poly Panda URDF."""
    out = cache_dir()
    urdf = out / "panda_lowpoly.urdf"
    if urdf.exists():
        return urdf
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".panda_lowpoly_", dir=out.parent))
    text = (STOCK_DIR / "panda_v2.urdf").read_text()

    def replace_visual(match: re.Match) -> str:
        rel = match.group(1)
        return _visual_block(_decimate_parts(STOCK_DIR / rel, tmp), out)

    text = re.sub(r'<visual>\s*<geometry>\s*<mesh filename="([^"]+\.glb)"\s*/>\s*</geometry>\s*</visual>',
                  replace_visual, text)
    text = text.replace('filename="franka_description/', f'filename="{STOCK_DIR}/franka_description/')
    (tmp / "panda_lowpoly.urdf").write_text(text)
    shutil.copy(STOCK_DIR / "panda_v2.srdf", tmp / "panda_lowpoly.srdf")
    try:
        os.replace(tmp, out)  # atomic: a concurrent worker may have won the race, which is fine
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
    return urdf


@register_agent()
class PandaLowPoly(Panda):
    uid = "panda_lowpoly"
    urdf_path = str(build_lowpoly_urdf())
