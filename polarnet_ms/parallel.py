"""Where episodes run: local worker processes, or a Ray cluster. Both look like a
``concurrent.futures`` executor (``submit(fn, *args) -> Future``), so callers stay the same.

Workers keep module-level caches (an env per task, a loaded policy) across calls: a local
process pool reuses its processes, and Ray reuses a worker process for tasks of one function.
"""

from __future__ import annotations

from concurrent.futures import Executor, Future, ProcessPoolExecutor
from multiprocessing import get_context

BACKENDS = ("process", "ray")


class RayExecutor(Executor):
    """Submit functions as Ray tasks (one CPU each) to the cluster in ``address`` (None: a local one)."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        import ray

        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=address, num_cpus=workers if address is None else None,
                     include_dashboard=False, log_to_driver=False)
        self._remote = {}

    def submit(self, fn, /, *args, **kwargs) -> Future:
        if fn not in self._remote:
            self._remote[fn] = self._ray.remote(num_cpus=1)(fn)
        return self._remote[fn].remote(*args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._ray.shutdown()


def make_executor(backend: str, workers: int, address: str | None = None) -> Executor:
    if backend == "process":
        return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
    if backend == "ray":
        return RayExecutor(address, workers)
    raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
