"""Keep N successful expert demos per task: parallel, resumable, deterministic.

Seeds are tried in order from ``seed_start``; the dataset is the first N successes, whatever the
number of workers (only a contiguous prefix of seeds is ever attempted). Each finished demo is a
part file written atomically; an attempts log records every seed tried, so an interrupted run
resumes where it stopped. A seed whose worker process dies twice (a simulator crash, an
out-of-memory kill) is a failed attempt with reason ``worker_crashed``. At the end the parts are
merged into ``trajectory.h5/.json`` and ``summary.json`` is written.
"""

from __future__ import annotations

import itertools
import json
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from polarnet_ms.cli import check_output_dir
from polarnet_ms.data.dataset import SCHEMA, TRAJECTORY, merge_parts
from polarnet_ms.jsonlog import append_row, read_rows, write_json
from polarnet_ms.parallel import WORKER_CRASHED, WorkerPool
from polarnet_ms.provenance import provenance

MAX_ATTEMPT_FACTOR = 3     # give up on a task after 3 N + 20 attempts


class GenerationError(RuntimeError):
    """Bad input or an unusable output directory; the message says what to do."""


@dataclass(frozen=True)
class TaskJob:
    task: str
    episodes: int
    seed_start: int
    variation: int | None   # None: drawn from each episode's seed
    task_dir: Path

    @property
    def parts_dir(self) -> Path:
        return self.task_dir / "parts"

    def settings(self) -> dict:
        from polarnet_ms.sim.base_env import SCENE_RULES

        return dict(task=self.task, seed_start=self.seed_start,
                    variation="all" if self.variation is None else self.variation, schema=SCHEMA,
                    scene_rules=SCENE_RULES)


def env_info(task: str) -> dict:
    import task_defs
    from polarnet_ms.sim.base_env import MAX_EPISODE_STEPS

    return dict(env_id=task_defs.env_id(task, importable=True), env_kwargs=dict(task_defs.ENV_KWARGS),
                max_episode_steps=MAX_EPISODE_STEPS)


# ----- worker side --------------------------------------------------------------------------------
_ENVS: dict = {}


def _recording_env(task: str):
    if task not in _ENVS:
        import task_defs
        from demo_gen.recorder import TrajectoryRecorder

        _ENVS[task] = TrajectoryRecorder(task_defs.make(task))
    return _ENVS[task]


def generate_one(task: str, seed: int, variation: int | None, parts_dir: str) -> dict:
    """Run one demo in this worker; write its part file if it succeeded; return a summary row."""
    from demo_gen.episode_runner import run_demo
    from polarnet_ms.data.dataset import write_part

    try:
        result = run_demo(_recording_env(task), task, seed, variation)
    except Exception as exc:  # noqa: BLE001 - a crash in one episode is recorded, not fatal
        return failed_attempt(seed, variation, f"error:{type(exc).__name__}: {exc}")
    if result.success:
        write_part(Path(parts_dir) / f"seed_{seed:07d}.h5", result.record, env_info(task))
    stats = {k: v for k, v in result.stats.items() if k != "planners"}
    return dict(seed=seed, variation=result.variation, success=result.success, reason=result.reason, stats=stats)


def failed_attempt(seed: int, variation: int | None, reason: str) -> dict:
    """The attempts-log row of a seed that ended without a demo's result (an exception, a dead worker)."""
    return dict(seed=seed, variation=variation, success=False, reason=reason)


# ----- orchestration --------------------------------------------------------------------------------
def _prepare(job: TaskJob) -> tuple[list[dict], set[int]]:
    """Check the directory, load the attempts log; returns (attempt rows, seeds already kept)."""
    check_output_dir(job.task_dir, GenerationError)
    job.parts_dir.mkdir(exist_ok=True)
    settings_path = job.task_dir / "settings.json"
    if settings_path.exists():
        previous, wanted = json.loads(settings_path.read_text()), job.settings()
        for key in ("schema", "scene_rules"):
            if previous.get(key) != wanted[key]:
                raise GenerationError(
                    f"{job.task_dir} was written under {key} {previous.get(key)!r}, this code writes "
                    f"{wanted[key]!r}: its demos cannot be extended; delete it or use another --out")
        if previous != wanted:
            raise GenerationError(
                f"{job.task_dir} holds demos made with --seed-start {previous['seed_start']} --variation "
                f"{previous['variation']}; rerun with those to resume or extend, or use another --out")
    else:
        write_json(settings_path, job.settings())
    rows = read_rows(job.parts_dir / "attempts.jsonl")
    kept = {int(p.stem.split("_")[1]) for p in job.parts_dir.glob("seed_*.h5")}
    merged = job.task_dir / f"{TRAJECTORY}.json"
    if merged.exists():
        kept |= {int(e["episode_seed"]) for e in json.loads(merged.read_text())["episodes"]}
    logged = {r["seed"] for r in rows}
    rows += [dict(seed=s, success=True, reason="ok", recovered=True) for s in sorted(kept - logged)]
    return rows, kept


def _summary(job: TaskJob, rows: list[dict], kept: int, wall_s: float, workers: int) -> dict:
    failures = Counter(r["reason"] for r in rows if not r["success"])
    successes = [r for r in rows if r["success"] and "stats" in r]
    demo_s = [r["stats"]["total_s"] for r in successes]
    capture = [ms for r in successes for ms in r["stats"]["capture_ms"][1:]]  # first capture pays start-up
    planning = [r["stats"]["planning_ms"] / max(1, r["stats"]["waypoints"]) for r in successes]
    checks = [r["stats"]["keystep_check"] for r in successes]
    median = lambda xs: float(sorted(xs)[len(xs) // 2]) if xs else None  # noqa: E731
    return dict(
        task=job.task, kept=kept, requested=job.episodes, attempts=len(rows),
        successes=sum(r["success"] for r in rows), success_rate=sum(r["success"] for r in rows) / max(1, len(rows)),
        failures=dict(failures), settings=job.settings(),
        seeds=dict(first=job.seed_start, last=max((r["seed"] for r in rows), default=None)),
        variations=dict(Counter(str(r["variation"]) for r in rows if r["success"] and "variation" in r)),
        keystep_check=dict(waypoints=sum(c["waypoints"] for c in checks), matched=sum(c["matched"] for c in checks),
                           extra_keysteps=sum(c["extra_keysteps"] for c in checks)),
        timing=dict(wall_s=wall_s, workers=workers, median_demo_s=median(demo_s),
                    median_capture_ms=median(capture), median_planning_ms_per_waypoint=median(planning)),
        provenance=provenance(),
    )


def run_task(job: TaskJob, pool: WorkerPool) -> dict:
    rows, kept = _prepare(job)
    log = (job.parts_dir / "attempts.jsonl").open("a")
    attempted = {r["seed"] for r in rows}
    untried = (seed for seed in itertools.count(job.seed_start) if seed not in attempted)
    successes = sum(r["success"] for r in rows)
    limit = MAX_ATTEMPT_FACTOR * job.episodes + 20

    def next_args(in_flight: int) -> tuple | None:
        """The next untried seed's arguments; None once the seeds in flight could complete the N demos
        (so only a contiguous prefix of seeds is ever tried) or would reach the attempt limit."""
        if successes + in_flight >= job.episodes or len(rows) + in_flight >= limit:
            return None
        return job.task, next(untried), job.variation, str(job.parts_dir)

    start = time.perf_counter()
    bar = tqdm(total=job.episodes, initial=min(successes, job.episodes), desc=job.task, unit="demo", dynamic_ncols=True)
    try:
        for (_, seed, variation, _), row in pool.run(generate_one, next_args):
            if row is WORKER_CRASHED:
                row = failed_attempt(seed, variation, WORKER_CRASHED)
            rows.append(row)
            append_row(log, row)
            if row["success"]:
                successes += 1
                bar.update(1)
            bar.set_postfix(success_rate=f"{successes / len(rows):.0%}")
    finally:
        bar.close()
        log.close()
    parts = sorted(job.parts_dir.glob("seed_*.h5"))
    import task_defs

    extra = dict(task=job.task, keeps_table_points=task_defs.task_class(job.task).keeps_table_points,
                 settings=job.settings())
    total = merge_parts(job.task_dir, parts, env_info(job.task), extra) if parts else len(kept)
    summary = _summary(job, rows, total, time.perf_counter() - start, pool.workers)
    write_json(job.task_dir / "summary.json", summary)
    return summary


def summary_line(s: dict) -> str:
    t = s["timing"]
    fails = ", ".join(f"{k} {v}" for k, v in sorted(s["failures"].items())) or "none"
    return (f"{s['task']}: kept {s['kept']}/{s['requested']} demos, {s['successes']}/{s['attempts']} attempts "
            f"succeeded ({s['success_rate']:.1%}); failures: {fails}; {t['wall_s']:.0f} s wall")


