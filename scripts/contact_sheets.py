"""Render a 4-camera contact sheet per task (docs/tasks/<task>.png): what the policy sees.

  .venv/bin/python scripts/contact_sheets.py [--tasks a,b|all] [--seeds 0,1,2] [--out docs/tasks]

Each row is one seed (variation drawn from it) at reset; columns are left_shoulder, right_shoulder,
wrist, front, upscaled 2x; the row title gives the first instruction.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

CAMERAS = ("left_shoulder", "right_shoulder", "wrist", "front")


def sheet(task: str, seeds: list[int], out: Path) -> Path:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import task_defs

    env = gym.make(task_defs.env_id(task), obs_mode="state", sim_backend="physx_cpu")
    base = env.unwrapped
    fig, axes = plt.subplots(len(seeds), len(CAMERAS), figsize=(2.6 * len(CAMERAS), 2.9 * len(seeds)), squeeze=False)
    for row, seed in enumerate(seeds):
        env.reset(seed=seed)
        keystep = base.capture(1.0)
        for col, cam in enumerate(CAMERAS):
            ax = axes[row, col]
            ax.imshow(keystep.cameras[cam].rgb)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(cam, fontsize=9)
        axes[row, 0].set_ylabel(f"seed {seed}, var {base.variation}", fontsize=8)
        axes[row, 1].text(0, -0.08, type(base).instructions(base.variation)[0], transform=axes[row, 1].transAxes,
                          fontsize=7, va="top")
    fig.suptitle(task, fontsize=11)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{task}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    env.close()
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="all")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--out", type=Path, default=Path("docs/tasks"))
    args = p.parse_args()
    import task_defs

    tasks = task_defs.select(args.tasks)
    for task in tasks:
        print(sheet(task, [int(s) for s in args.seeds.split(",")], args.out))


if __name__ == "__main__":
    main()
