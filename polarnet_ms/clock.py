"""Wall time a process spent running, less the time it was stopped.

A training run that shares a machine may be paused (``kill -STOP``, a suspended laptop, a batch
scheduler's preemption) and continued later; its wall clock then counts the pause as training time.
``RunningClock`` books such gaps apart: a daemon thread wakes every ``tick`` seconds, and a wake-up
late by more than ``gap`` seconds means the process did not run in between.
"""

from __future__ import annotations

import threading
import time


class RunningClock:
    def __init__(self, tick: float = 1.0, gap: float = 3.0):
        self.tick, self.gap = tick, gap
        self.started = time.monotonic()
        self.paused_s = 0.0
        self._stop = threading.Event()
        threading.Thread(target=self._watch, name="running-clock", daemon=True).start()

    def _watch(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self.tick):
            now = time.monotonic()
            if now - last > self.tick + self.gap:
                self.paused_s += now - last - self.tick
            last = now

    def running_s(self) -> float:
        """Seconds since construction, stopped time left out."""
        return time.monotonic() - self.started - self.paused_s

    def close(self) -> None:
        self._stop.set()
