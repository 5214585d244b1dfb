"""Are the experts' targets rigid in the frame of the object they act on?

    .venv/bin/python scripts/target_continuity.py data/demos/turn_tap data/demos/close_jar [--json out.json]

For every keystep target of every demo, the dataset records the entity the expert's waypoint is rigid
in (its *anchor*) and that entity's world pose when the policy observes the scene (docs/DATASET.md).
This script expresses each target TCP pose in its anchor's frame and, over the demos of one variation,
measures how far the targets spread: per (variation, keystep index, waypoint) group, the medoid
orientation (the target with the least summed angle to the others) and each target's angle to it. A
target rigid in its object's frame spreads by the arm's tracking error only (a few degrees); a grasp
chosen by a rule in the robot's frame flips by pi between scenes and shows as targets ~180 deg from the
medoid. ``flips`` counts targets more than 90 deg from their group's medoid.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

FLIP_DEG = 90.0


def relative_targets(tcp: np.ndarray, anchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tcp, anchor (K, 7) world [xyz, quat xyzw] -> (K, 3) positions (m) and (K, 3, 3) rotations of the
    targets in their anchors' frames."""
    r_anchor, r_tcp = Rotation.from_quat(anchor[:, 3:]), Rotation.from_quat(tcp[:, 3:])
    return r_anchor.inv().apply(tcp[:, :3] - anchor[:, :3]), (r_anchor.inv() * r_tcp).as_matrix()


def geodesic_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> angle between them (degrees)."""
    cos = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def group_spread(positions: np.ndarray, rotations: np.ndarray) -> dict:
    """(n, 3) m and (n, 3, 3) targets of one group -> angle (deg) and distance (cm) of each to the medoid."""
    pairwise = geodesic_deg(rotations[:, None], rotations[None, :])           # (n, n)
    medoid = int(np.argmin(pairwise.sum(axis=1)))
    angles = pairwise[medoid]
    distances = 100 * np.linalg.norm(positions - positions[medoid], axis=1)
    return dict(n=len(angles), angles=angles, distances=distances, flips=int(np.sum(angles > FLIP_DEG)))


def episode_targets(task_dir: Path) -> tuple[list[tuple], int]:
    """-> ([(variation, keystep index, waypoint name, position (3,), rotation (3, 3))] of every anchored
    target in ``task_dir``'s dataset, number of targets without an anchor). Reads the HDF5 arrays only:
    no simulator, no model, no images."""
    from polarnet_ms.data.dataset import DemoDataset

    targets, unanchored = [], 0
    ds = DemoDataset(task_dir)
    try:
        for i, ep in enumerate(ds.meta):
            anchor_pose = ds.keystep_array(i, "anchor_pose")
            rows = [k for k, name in enumerate(ep["keystep_anchors"])
                    if k and name and np.all(np.isfinite(anchor_pose[k]))]
            unanchored += len(anchor_pose) - 1 - len(rows)
            if rows:
                positions, rotations = relative_targets(ds.keystep_array(i, "tcp_pose")[rows], anchor_pose[rows])
                targets += [(int(ep["variation"]), k, ep["keystep_waypoints"][k], positions[j], rotations[j])
                            for j, k in enumerate(rows)]
    finally:
        ds.close()
    return targets, unanchored


def task_continuity(task_dir: Path) -> dict:
    """Spread of ``task_dir``'s targets in their anchors' frames, summarised over its groups."""
    groups: dict[tuple, list] = defaultdict(list)
    targets, unanchored = episode_targets(task_dir)
    for variation, k, name, p, r in targets:
        groups[(variation, k, name)].append((p, r))
    spreads = {key: group_spread(np.stack([p for p, _ in g]), np.stack([r for _, r in g]))
               for key, g in groups.items() if len(g) >= 2}
    if not spreads:
        return dict(task=task_dir.name, groups=0, unanchored=unanchored)
    angles = np.concatenate([s["angles"] for s in spreads.values()])
    distances = np.concatenate([s["distances"] for s in spreads.values()])
    return dict(task=task_dir.name, groups=len(spreads), targets=int(len(angles)),
                rot_deg_median=float(np.median(angles)), rot_deg_p95=float(np.percentile(angles, 95)),
                rot_deg_max=float(angles.max()), pos_cm_median=float(np.median(distances)),
                pos_cm_max=float(distances.max()), flips=int(sum(s["flips"] for s in spreads.values())),
                unanchored=unanchored,
                flipped_groups=sorted(f"v{v} k{k} {n}" for (v, k, n), s in spreads.items() if s["flips"]))


def markdown(rows: list[dict]) -> str:
    lines = ["| task | groups | targets | rotation spread median / p95 / max (deg) | position spread median / max (cm) "
             "| flips (> 90 deg) | targets without anchor |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["groups"]:
            lines.append(f"| {r['task']} | 0 | – | – | – | – | {r['unanchored']} |")
            continue
        lines.append(f"| {r['task']} | {r['groups']} | {r['targets']} | {r['rot_deg_median']:.1f} / "
                     f"{r['rot_deg_p95']:.1f} / {r['rot_deg_max']:.1f} | {r['pos_cm_median']:.1f} / "
                     f"{r['pos_cm_max']:.1f} | {r['flips']} | {r['unanchored']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from polarnet_ms.cli import dataset_table_command
    from polarnet_ms.data.dataset import DatasetError

    return dataset_table_command(argv, __doc__.split("\n\n")[0], task_continuity, markdown, (DatasetError,))


if __name__ == "__main__":
    sys.exit(main())
