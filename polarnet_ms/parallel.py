"""Where jobs run: local worker processes, or a Ray cluster, behind one bounded submit/wait loop
(:meth:`WorkerPool.run`) that demo generation and evaluation share.

Workers keep module-level caches (an env per task, a loaded policy) across calls: a local worker
process lives on between its jobs, and Ray reuses a worker process for tasks of one function.

A worker that dies (a simulator crash, an out-of-memory kill) costs its job one more try; a job whose
worker dies twice comes back as :data:`WORKER_CRASHED` and the run goes on. Each local worker is a
one-process pool running one job at a time, so a dead process names its job and no other job is lost
(a shared ``ProcessPoolExecutor`` fails every pending job with ``BrokenProcessPool`` when any one of
its workers dies, and cannot say whose job killed it).
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Callable, Iterator

BACKENDS = ("process", "ray")
WORKER_CRASHED = "worker_crashed"  # what WorkerPool.run yields for a job whose worker died twice; the reason recorded


class _ProcessSlots:
    """``workers`` local one-process pools (spawned, not forked), each running one job at a time."""

    def __init__(self, workers: int):
        self.died = (BrokenProcessPool,)
        self._idle = [self._slot() for _ in range(workers)]
        self._busy: dict[Future, ProcessPoolExecutor] = {}

    @staticmethod
    def _slot() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn"))

    def submit(self, fn, args: tuple) -> Future:
        """Run ``fn(*args)`` in an idle slot (the caller keeps at most ``workers`` jobs in flight)."""
        slot = self._idle.pop()
        future = slot.submit(fn, *args)
        self._busy[future] = slot
        return future

    def release(self, future: Future, died: bool) -> None:
        """Make ``future``'s slot idle again; a slot whose process died is replaced by a fresh one."""
        slot = self._busy.pop(future)
        if died:
            slot.shutdown(wait=False)
            slot = self._slot()
        self._idle.append(slot)

    def shutdown(self) -> None:
        for slot in [*self._idle, *self._busy.values()]:
            slot.shutdown()


class _RayTasks:
    """Each job a Ray task (one CPU) on the cluster at ``address`` (None: a local one with ``workers`` CPUs).
    Ray does not retry a task whose worker died: WorkerPool.run does, as for local workers."""

    def __init__(self, address: str | None, workers: int):
        import ray

        self._ray = ray
        self.died = (ray.exceptions.WorkerCrashedError, ray.exceptions.OutOfMemoryError)
        if not ray.is_initialized():
            ray.init(address=address, num_cpus=workers if address is None else None,
                     include_dashboard=False, log_to_driver=False)
        self._remote = {}

    def submit(self, fn, args: tuple) -> Future:
        if fn not in self._remote:
            self._remote[fn] = self._ray.remote(num_cpus=1, max_retries=0)(fn)
        return self._remote[fn].remote(*args).future()

    def release(self, future: Future, died: bool) -> None:
        """Nothing to do: Ray replaces a dead worker itself."""

    def shutdown(self) -> None:
        self._ray.shutdown()


class WorkerPool:
    """``workers`` parallel workers: local processes (``backend="process"``) or Ray tasks on the cluster at
    ``address`` (``backend="ray"``; None: a local Ray instance). A context manager; one pool may serve
    several :meth:`run` loops in turn, its workers keeping their caches."""

    def __init__(self, backend: str, workers: int, address: str | None = None):
        if backend == "process":
            self._backend = _ProcessSlots(workers)
        elif backend == "ray":
            self._backend = _RayTasks(address, workers)
        else:
            raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
        self.workers = workers

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self._backend.shutdown()

    def run(self, fn: Callable, next_args: Callable[[int], tuple | None]) -> Iterator[tuple[tuple, object]]:
        """Run ``fn(*args)`` for each ``args = next_args(in_flight)`` (``in_flight``: calls submitted and not
        yet yielded), at most ``workers`` at a time, and yield ``(args, result)`` as calls finish.

        ``next_args`` returning None means nothing more to submit for now: it is asked again after every
        result, and the loop ends when it returns None with nothing in flight. A call whose worker died is
        submitted once more; if that worker dies too, the call's result is :data:`WORKER_CRASHED`. An
        exception the call raises is raised here.
        """
        in_flight: dict[Future, tuple[tuple, bool]] = {}  # future -> (args, is a retry)
        while True:
            while len(in_flight) < self.workers and (args := next_args(len(in_flight))) is not None:
                in_flight[self._backend.submit(fn, args)] = (args, False)
            if not in_flight:
                return
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in done:
                args, retried = in_flight.pop(future)
                died = isinstance(future.exception(), self._backend.died)
                self._backend.release(future, died)
                if not died:
                    yield args, future.result()
                elif not retried:
                    in_flight[self._backend.submit(fn, args)] = (args, True)  # into the slot just freed
                else:
                    yield args, WORKER_CRASHED
