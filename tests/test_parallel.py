"""polarnet_ms.parallel: a worker killed mid-run costs its job one more try and no other job anything;
a job that kills its worker every time is recorded as worker_crashed, in the shared loop, in eval.mtmv
and in demo_gen (whose resumed run does not try that seed again)."""

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

import demo_gen.__main__ as demo_gen_cli
from demo_gen import generate
from eval import mtmv
from polarnet_ms.data.dataset import DemoDataset
from polarnet_ms.parallel import BACKENDS, WORKER_CRASHED, WorkerPool

# the real ones: workers import this module with eval.mtmv and demo_gen.generate unpatched
_evaluate_one, _generate_one = mtmv.evaluate_one, generate.generate_one


def job(name: str, scratch: str) -> str:
    """Count this try in ``scratch/<name>.tries``; "flaky" kills its worker on its first try, "doomed" on
    every try; the others take a moment, so they are running when a worker dies."""
    tries = Path(scratch) / f"{name}.tries"
    with tries.open("a") as f:
        f.write("x")
    if name == "doomed" or (name == "flaky" and tries.read_text() == "x"):
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.5)
    return name.upper()


def evaluate_or_die(spec, task, index, *rest):
    """eval.mtmv's episode, except that episode 2 kills its worker on every try."""
    if index == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return _evaluate_one(spec, task, index, *rest)


def generate_or_die(task, seed, *rest):
    """demo_gen's attempt, except that seed 1 kills its worker on every try."""
    if seed == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return _generate_one(task, seed, *rest)


def handing_out(calls: list[tuple]):
    """A ``next_args`` for WorkerPool.run that hands out ``calls`` in order."""
    queue = iter(calls)
    return lambda in_flight: next(queue, None)


@pytest.fixture
def job_by_value():
    """Ray's workers cannot import this test module: Ray sends its functions by value meanwhile."""
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_dead_worker_costs_only_its_own_job_one_retry(tmp_path, backend, job_by_value):
    names = ["a", "flaky", "b", "doomed", "c", "d"]
    with WorkerPool(backend, 2) as pool:
        results = {args[0]: result for args, result in pool.run(job, handing_out([(n, str(tmp_path)) for n in names]))}
    assert results == dict(a="A", flaky="FLAKY", b="B", doomed=WORKER_CRASHED, c="C", d="D")
    tries = {name: len((tmp_path / f"{name}.tries").read_text()) for name in names}
    assert tries == dict(a=1, flaky=2, b=1, doomed=2, c=1, d=1)


def test_evaluation_records_a_crashing_episode_and_finishes(tmp_path, monkeypatch):
    monkeypatch.setattr(mtmv, "evaluate_one", evaluate_or_die)
    out = tmp_path / "noop"
    args = ["--ckpt", "noop", "--tasks", "open_drawer", "--episodes", "4", "--workers", "2", "--out", str(out)]
    assert mtmv.main(args) == 0
    rows = sorted(map(json.loads, (out / "results.jsonl").read_text().splitlines()), key=lambda r: r["index"])
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert [r["reason"] == WORKER_CRASHED for r in rows] == [False, False, True, False]
    assert not rows[2]["success"] and all(set(r) == set(rows[0]) for r in rows)
    report = json.loads((out / "report.json").read_text())["per_task"]["open_drawer"]
    assert report["n"] == 4 and report["failures_by_reason"][WORKER_CRASHED] == 1


def test_demo_generation_logs_a_crashing_seed_and_resumes_past_it(tmp_path, monkeypatch):
    monkeypatch.setattr(generate, "generate_one", generate_or_die)
    args = ["--task", "push_buttons", "--episodes", "2", "--out", str(tmp_path), "--workers", "2"]
    assert demo_gen_cli.main(args) == 0
    log = tmp_path / "push_buttons" / "parts" / "attempts.jsonl"
    crashed = [r for r in map(json.loads, log.read_text().splitlines()) if r["seed"] == 1]
    assert [(r["success"], r["reason"]) for r in crashed] == [(False, WORKER_CRASHED)]
    demos = DemoDataset(tmp_path / "push_buttons")
    assert len(demos) == 2 and 1 not in [demos[i].seed for i in range(2)]
    summary = json.loads((tmp_path / "push_buttons" / "summary.json").read_text())
    assert summary["failures"][WORKER_CRASHED] == 1
    before = log.read_text()
    assert demo_gen_cli.main(args) == 0 and log.read_text() == before
