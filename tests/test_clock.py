"""The training clock leaves out the time a process was stopped (kill -STOP ... kill -CONT)."""

import json
import signal
import subprocess
import sys
import time

CHILD = """
import json, time
from polarnet_ms.clock import RunningClock
clock = RunningClock()
print("started", flush=True)
for _ in range(40):          # 4 s of running, in short sleeps
    time.sleep(0.1)
print(json.dumps(dict(running=clock.running_s(), paused=clock.paused_s)), flush=True)
"""


def test_stopped_time_is_booked_as_a_pause():
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "started"
    time.sleep(1.0)
    child.send_signal(signal.SIGSTOP)
    time.sleep(6.0)
    child.send_signal(signal.SIGCONT)
    out, _ = child.communicate(timeout=60)
    times = json.loads(out)
    assert 4.0 <= times["paused"] <= 8.0, times     # the 6 s stop, give or take the 1 s tick
    assert 3.5 <= times["running"] <= 7.0, times    # the 4 s of sleeps, not the 10 s of wall time
