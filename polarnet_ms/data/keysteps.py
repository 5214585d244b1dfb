"""RLBench/PerAct keyframe discovery (``keypoint_discovery``), on per-frame arrays.

Frame i is a keystep if the gripper open state changed from frame i-1, or it is the last frame,
or the arm has stopped: all joint velocities within +-0.1 rad/s, the gripper state unchanged over
frames i-2..i+1, i < T-2, and at least 4 frames since the previous stop. If the last two keysteps
are consecutive the earlier is dropped; frame 0 is always first.
"""

from __future__ import annotations

import numpy as np

VELOCITY_TOLERANCE = 0.1  # rad/s
REFRACTORY_FRAMES = 4


def discover_keysteps(joint_velocities: np.ndarray, gripper_open: np.ndarray) -> list[int]:
    """``joint_velocities`` (T, 7) rad/s and ``gripper_open`` (T,) in {0, 1} -> keystep frame indices."""
    n = len(gripper_open)
    keysteps: list[int] = []
    buffer = 0
    previous_open = gripper_open[0]
    for i in range(n):
        window = gripper_open[max(0, i - 2): i + 2]
        stopped = (buffer <= 0 and np.allclose(joint_velocities[i], 0.0, atol=VELOCITY_TOLERANCE)
                   and i < n - 2 and np.all(window == gripper_open[i]))
        buffer = REFRACTORY_FRAMES if stopped else buffer - 1
        last = i == n - 1
        if i != 0 and (gripper_open[i] != previous_open or last or stopped):
            keysteps.append(i)
        previous_open = gripper_open[i]
    if len(keysteps) > 1 and keysteps[-1] - 1 == keysteps[-2]:
        keysteps.pop(-2)
    return [0] + keysteps


def match_waypoints(keysteps: list[int], arrivals: list[int], settled: list[int], tolerance: int = 3) -> dict:
    """Cross-check keysteps against the expert's waypoints.

    ``arrivals[i]``: frame where the timed path to waypoint i ended; ``settled[i]``: frame where
    the arm had settled and its gripper action finished. Returns how many waypoints have a keystep
    within ``tolerance`` frames of their arrival or settling, and how many keysteps (after frame 0)
    fall outside every ``[arrival - tolerance, settled + tolerance]`` window.
    """
    ks = np.asarray(keysteps[1:], dtype=np.int64)
    windows = [(a - tolerance, s + tolerance) for a, s in zip(arrivals, settled)]
    matched = sum(bool(np.any((ks >= lo) & (ks <= hi))) for lo, hi in windows)
    extra = sum(not any(lo <= k <= hi for lo, hi in windows) for k in ks)
    return dict(waypoints=len(windows), matched=int(matched), extra_keysteps=int(extra))


def waypoint_of_keysteps(keysteps: list[int], arrivals: list[int], settled: list[int], tolerance: int = 3) -> list[int]:
    """For each keystep after frame 0, the index of the waypoint whose motion reached it: the first
    waypoint whose ``[arrival - tolerance, settled + tolerance]`` window holds the keystep, else (an
    extra keystep, mid-motion) the first waypoint not yet settled by then; -1 for frame 0."""
    out = [-1]
    for k in keysteps[1:]:
        inside = [i for i, (a, s) in enumerate(zip(arrivals, settled)) if a - tolerance <= k <= s + tolerance]
        pending = [i for i, s in enumerate(settled) if s >= k]
        out.append(inside[0] if inside else (pending[0] if pending else len(settled) - 1))
    return out
