"""Where a checkpoint's position error comes from: the heatmap over the cloud's points, or the offsets
from them, split by how far each target lies from the nearest point of its cloud.

    .venv/bin/python scripts/position_errors.py --ckpt checkpoints/multitask18.pt --episodes 10 \
        data/demos/close_jar data/demos/meat_off_grill [--json OUT]

Each keystep of the first EPISODES demos of each dataset is teacher-forced (the demo's observation in,
the next keystep's position compared), as in training's validation. Per distance band (0-1, 1-3, 3-6 and
over 6 cm from the nearest cloud point) it prints the keysteps' share and median errors: the prediction's,
and that of the heatmap's mean point without the offsets. A target far from every point (an approach or
a lift above the object) can only be reached through the offsets.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

BANDS_CM = ((0, 1), (1, 3), (3, 6), (6, np.inf))


def keystep_rows(policy, episode) -> list[tuple[float, float, float]]:
    """[(target's distance to the nearest point, prediction error, heatmap-mean error)] in cm per keystep."""
    import torch

    seen = {}
    hook = policy.model.register_forward_hook(lambda module, inputs, out: seen.update(out=out))
    rows = []
    try:
        for k, target in enumerate(episode.actions()):
            pred = policy.act(episode.keysteps[k], episode.instructions[0], k, task=episode.task)
            points = seen["out"]["points"][0].float()                           # (N, 3) m
            heat = seen["out"]["heatmap"][0].float()                            # (N,)
            goal = torch.as_tensor(target[:3], dtype=torch.float32)
            near = float((points - goal).norm(dim=-1).min()) * 100
            centroid = (heat.unsqueeze(-1) * points).sum(0)
            rows.append((near, float(np.linalg.norm(pred[:3] - target[:3])) * 100,
                         float((centroid - goal).norm()) * 100))
    finally:
        hook.remove()
    return rows


def bands(rows: np.ndarray) -> list[dict]:
    """rows (K, 3) from :func:`keystep_rows` -> per distance band: share of keysteps and median errors."""
    out = []
    for lo, hi in BANDS_CM:
        inside = rows[(rows[:, 0] >= lo) & (rows[:, 0] < hi)]
        if len(inside):
            out.append(dict(band_cm=[lo, None if np.isinf(hi) else hi], keysteps=len(inside),
                            share=round(len(inside) / len(rows), 3), pos_cm=round(float(np.median(inside[:, 1])), 2),
                            heatmap_cm=round(float(np.median(inside[:, 2])), 2)))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True, help="PolarNet checkpoint")
    p.add_argument("--episodes", type=int, default=10, help="demos per dataset")
    p.add_argument("--json", type=Path, default=None, help="write the bands per dataset here")
    p.add_argument("datasets", nargs="+", type=Path, help="demo_gen datasets (DIR/<task>)")
    args = p.parse_args(argv)

    import torch

    from polarnet_ms.checkpoint import CheckpointError
    from polarnet_ms.data.dataset import DatasetError, DemoDataset
    from polarnet_ms.jsonlog import write_json
    from polarnet_ms.policy import PolarNetPolicy

    torch.set_num_threads(1)   # as the evaluator's workers (eval/mtmv.py)
    try:
        policy = PolarNetPolicy.from_checkpoint(args.ckpt)
        demos = [DemoDataset(d) for d in args.datasets]
    except (CheckpointError, DatasetError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = {}
    for ds in demos:
        rows = np.array([r for i in range(min(args.episodes, len(ds))) for r in keystep_rows(policy, ds[i])])
        report[ds.task] = dict(keysteps=len(rows), pos_cm=round(float(np.median(rows[:, 1])), 2),
                               heatmap_cm=round(float(np.median(rows[:, 2])), 2), bands=bands(rows))
        print(f"{ds.task}: {len(rows)} keysteps, position {report[ds.task]['pos_cm']} cm (heatmap's mean point "
              f"{report[ds.task]['heatmap_cm']} cm)")
        for b in report[ds.task]["bands"]:
            hi = "" if b["band_cm"][1] is None else f"-{b['band_cm'][1]}"
            print(f"  target {b['band_cm'][0]}{hi or '+'} cm from the cloud: {100 * b['share']:3.0f} % of keysteps, "
                  f"position {b['pos_cm']:5.1f} cm, heatmap's mean point {b['heatmap_cm']:5.1f} cm")
    if args.json:
        write_json(args.json, dict(checkpoint=args.ckpt, episodes=args.episodes, tasks=report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
