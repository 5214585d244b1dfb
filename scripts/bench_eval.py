"""Evaluation throughput: episodes/minute and where the time goes (policy, planning, simulation, rendering).

  .venv/bin/python scripts/bench_eval.py --episodes 25 --workers 2 [--ckpt runs/x/last.pt]

Runs ``python -m eval.mtmv`` for the expert (and a PolarNet checkpoint if given) into a temporary
directory and prints, per agent: wall time, episodes/minute, the mean seconds per episode spent in
each component, and PolarNet's extra cost per keystep (policy + rendering).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def bench(agent: str, tasks: str, episodes: int, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "eval.mtmv", "--ckpt", agent, "--tasks", tasks, "--episodes",
                              str(episodes), "--workers", str(workers), "--out", out], capture_output=True, text=True)
        wall = time.perf_counter() - start
        if run.returncode != 0:
            raise SystemExit(run.stderr)
        report = json.loads((Path(out) / "report.json").read_text())
        rows = [json.loads(line) for line in (Path(out) / "results.jsonl").read_text().splitlines()]
    keysteps = sum(r["keysteps"] for r in rows)
    split = {k: sum(r["time_s"][k] for r in rows) / len(rows)
             for k in ("policy", "planning", "simulation", "rendering")}
    return dict(agent=agent, episodes=len(rows), workers=workers, wall_s=wall,
                episodes_per_minute=60 * len(rows) / wall, mean_success_rate=report["mean_success_rate"],
                seconds_per_episode=split, keysteps_per_episode=keysteps / len(rows),
                policy_and_rendering_ms_per_keystep=1000 * (split["policy"] + split["rendering"]) * len(rows)
                / keysteps)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="all")
    p.add_argument("--episodes", type=int, default=25)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ckpt", default=None, help="a PolarNet checkpoint to measure too")
    args = p.parse_args()
    for agent in ["expert"] + ([args.ckpt] if args.ckpt else []):
        print(json.dumps(bench(agent, args.tasks, args.episodes, args.workers), indent=1), flush=True)


if __name__ == "__main__":
    main()
