"""Render a 4-camera contact sheet per task (docs/tasks/<task>.png): what the policy sees.

  .venv/bin/python scripts/contact_sheets.py [--tasks a,b|all] [--seeds 0,1,2] [--out docs/tasks]

Each row is one seed (variation drawn from it) at reset; columns are left_shoulder, right_shoulder,
wrist, front; the row's title gives the seed, the variation and its first instruction.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from polarnet_ms.data.episode import CAMERAS


def sheet(task: str, seeds: list[int], out: Path) -> Path:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import task_defs

    env = gym.make(task_defs.env_id(task), obs_mode="state", sim_backend="physx_cpu")
    base = env.unwrapped
    # One sub-figure per seed, titled with its instruction: a long instruction wraps nothing and
    # shrinks no panel (constrained layout keeps the images their size).
    fig = plt.figure(figsize=(2.6 * len(CAMERAS), 2.9 * len(seeds)), layout="constrained")
    rows = fig.subfigures(len(seeds), 1, squeeze=False)[:, 0]
    for sub, seed in zip(rows, seeds):
        env.reset(seed=seed)
        keystep = base.capture(1.0)
        instruction = type(base).instructions(base.variation)[0]
        sub.suptitle(f"seed {seed}, variation {base.variation}: {instruction}", fontsize=8)
        for ax, cam in zip(sub.subplots(1, len(CAMERAS)), CAMERAS):
            ax.imshow(keystep.cameras[cam].rgb)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(cam, fontsize=8)
    fig.suptitle(task, fontsize=11)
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
