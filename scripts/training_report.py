"""Training report: the loss curve (PNG) and position/rotation/open errors on held-out demos.

  .venv/bin/python scripts/training_report.py --run runs/od_single --heldout data/od_heldout/open_drawer \
      --png docs/training_open_drawer.png

Errors compare the policy's prediction at keystep k with the demo's keystep k+1 (its training target),
for every keystep of every held-out demo: position error in cm, rotation error in degrees (geodesic,
sign-symmetric), and open-state accuracy. ``instruction_sensitivity`` asks whether the policy reads
the instruction: how far its first target moves when a demo's instruction is swapped for another
variation's (cm; near 0 = the instruction is ignored). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def loss_curves(tb_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tb_dir))
    acc.Reload()
    return {tag: (np.array([e.step for e in acc.Scalars(tag)]), np.array([e.value for e in acc.Scalars(tag)]))
            for tag in acc.Tags()["scalars"] if tag.startswith("loss/")}


def plot(curves: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for tag, (steps, values) in sorted(curves.items()):
        ax.plot(steps, values, label=tag.split("/", 1)[1])
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def heldout_errors(ckpt: Path, heldout: Path) -> dict:
    import torch

    from polarnet_ms.data.dataset import DemoDataset
    from polarnet_ms.policy import PolarNetPolicy
    from polarnet_ms.training.loss import action_errors

    policy = PolarNetPolicy.from_checkpoint(str(ckpt))
    ds = DemoDataset(heldout)
    episodes = [ds[i] for i in range(len(ds))]
    preds, targets = [], []
    for ep in episodes:
        for k, target in enumerate(ep.actions()):
            preds.append(policy.act(ep.keysteps[k], ep.instructions[0], k, task=ep.task))
            targets.append(target)
    p, t = torch.tensor(np.array(preds)), torch.tensor(np.array(targets))
    errs = {k: v.numpy() for k, v in action_errors(p[:, :3], p[:, 3:7], p[:, 7], t).items()}

    def stats(x):
        return dict(mean=float(np.mean(x)), median=float(np.median(x)), p90=float(np.percentile(x, 90)))

    return dict(episodes=len(ds), keysteps=len(preds), position_cm=stats(errs["pos_cm"]),
                rotation_deg=stats(errs["rot_deg"]), open_accuracy=float(np.mean(errs["open_acc"])),
                instruction=instruction_sensitivity(policy, episodes))


def instruction_sensitivity(policy, episodes) -> dict:
    """First-keystep target shift (cm) between each demo's own instruction and every other variation's
    first instruction among ``episodes``, with the first keystep's position error (cm) beside it."""
    others = {ep.variation: ep.instructions[0] for ep in episodes}
    shifts, errors = [], []
    for ep in episodes:
        own = policy.act(ep.keysteps[0], ep.instructions[0], 0, task=ep.task)[:3]
        errors.append(100 * np.linalg.norm(own - ep.actions()[0][:3]))
        for variation, text in others.items():
            if variation != ep.variation:
                shifts.append(100 * np.linalg.norm(policy.act(ep.keysteps[0], text, 0, task=ep.task)[:3] - own))
    return dict(pairs=len(shifts), shift_cm_mean=float(np.mean(shifts)) if shifts else None,
                first_keystep_error_cm_median=float(np.median(errors)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True, help="training output directory (last.pt, tb/)")
    p.add_argument("--heldout", type=Path, required=True, help="held-out dataset directory DIR/<task>")
    p.add_argument("--ckpt", type=Path, default=None, help="checkpoint to test (default RUN/last.pt)")
    p.add_argument("--png", type=Path, default=None)
    args = p.parse_args()
    from polarnet_ms.checkpoint import CheckpointError, load_checkpoint

    ckpt = args.ckpt or args.run / "last.pt"
    try:
        ck = load_checkpoint(ckpt)   # tensors and plain data only: nothing in the file runs
    except CheckpointError as e:
        sys.exit(f"error: {e}")
    curves = loss_curves(args.run / "tb")
    if args.png:
        plot(curves, args.png, f"PolarNet width {ck['model_config']['width']}, {ck['step']} steps, tasks {ck['tasks']}")
    final = {tag: float(values[-5:].mean()) for tag, (_, values) in curves.items()}
    print(json.dumps(dict(step=ck["step"], final_train_loss=final, heldout=heldout_errors(ckpt, args.heldout),
                          train_config={k: ck["train_config"][k]
                                        for k in ("width", "batch_episodes", "num_steps", "lr", "npoints")}),
                     indent=1))


if __name__ == "__main__":
    main()
