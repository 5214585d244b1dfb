"""Why test episodes fail: a policy's error at each keystep of the expert's demo of the same test scene,
beside that episode's outcome.

    .venv/bin/python -m demo_gen --task turn_tap --episodes 25 --seed-start 1000000 --out runs/testdemos
    .venv/bin/python scripts/keystep_errors.py --ckpt checkpoints/turn_tap_probe.pt \
        --demos runs/testdemos/turn_tap --results runs/eval/tt_heat/results.jsonl [--json OUT]

The evaluator's test scenes are seeds 1,000,000 on (eval.mtmv --seed); demo_gen on those seeds records the
scripted expert in the same scenes (a seed the expert fails is skipped). Each keystep is teacher-forced:
the policy sees the demo's observation at keystep k and its prediction is compared with keystep k + 1's
pose, as in training's validation (position error in cm and its vertical part, geodesic rotation error in
degrees). Prints one line per episode and the median errors of the successful and the failed episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def keystep_errors(policy, episode) -> list[dict]:
    """[{pos_cm, dz_cm, rot_deg, open_ok}] for each keystep of ``episode`` with a target."""
    import torch

    from polarnet_ms.training.loss import action_errors

    rows = []
    for k, target in enumerate(episode.actions()):
        pred = torch.tensor(np.array([policy.act(episode.keysteps[k], episode.instructions[0], k,
                                                 task=episode.task)]))           # (1, 8): xyz m, quat xyzw, open
        goal = torch.tensor(np.array([target]))
        err = action_errors(pred[:, :3], pred[:, 3:7], pred[:, 7], goal)
        rows.append(dict(pos_cm=round(float(err["pos_cm"][0]), 2), dz_cm=round(100 * float(pred[0, 2] - goal[0, 2]), 2),
                         rot_deg=round(float(err["rot_deg"][0]), 1), open_ok=bool(err["open_acc"][0] > 0.5)))
    return rows


def summary(episodes: list[dict]) -> dict:
    """Median error per keystep index, for the successful and for the failed episodes."""
    out = {}
    for name, group in (("success", [e for e in episodes if e["success"]]),
                        ("failure", [e for e in episodes if e["success"] is False])):
        depth = max((len(e["keysteps"]) for e in group), default=0)
        out[name] = dict(episodes=len(group), keysteps=[
            {key: round(float(np.median([e["keysteps"][k][key] for e in group if len(e["keysteps"]) > k])), 2)
             for key in ("pos_cm", "dz_cm", "rot_deg")} for k in range(depth)])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", required=True, help="PolarNet checkpoint")
    p.add_argument("--demos", type=Path, required=True, help="demo_gen dataset of the test seeds (DIR/<task>)")
    p.add_argument("--results", type=Path, required=True, help="the evaluation's results.jsonl")
    p.add_argument("--json", type=Path, default=None, help="write the per-episode errors and the summary here")
    args = p.parse_args(argv)

    import torch

    from polarnet_ms.checkpoint import CheckpointError
    from polarnet_ms.data.dataset import DatasetError, DemoDataset
    from polarnet_ms.jsonlog import write_json
    from polarnet_ms.policy import PolarNetPolicy

    torch.set_num_threads(1)   # as the evaluator's workers (eval/mtmv.py)
    try:
        demos = DemoDataset(args.demos)
        outcome = {(r["task"], r["seed"]): r for r in map(json.loads, args.results.read_text().splitlines())}
        policy = PolarNetPolicy.from_checkpoint(args.ckpt)
    except (CheckpointError, DatasetError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    episodes = []
    for i in range(len(demos)):
        ep = demos[i]
        row = outcome.get((ep.task, ep.seed), {})
        episodes.append(dict(seed=ep.seed, variation=ep.variation, success=row.get("success"),
                             reason=row.get("reason", "not evaluated"), keysteps=keystep_errors(policy, ep)))
        cells = " | ".join(f"k{k}: {e['pos_cm']:5.1f} cm (dz {e['dz_cm']:+5.1f}) {e['rot_deg']:5.1f} deg"
                           for k, e in enumerate(episodes[-1]["keysteps"]))
        print(f"{ep.seed} v{ep.variation} {episodes[-1]['reason']:14s} {cells}")
    result = summary(episodes)
    print(json.dumps(result))
    if args.json:
        write_json(args.json, dict(checkpoint=args.ckpt, demos=str(args.demos), episodes=episodes, summary=result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
