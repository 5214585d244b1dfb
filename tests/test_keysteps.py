"""RLBench's keyframe heuristic on synthetic traces, and the waypoint cross-check."""

import numpy as np

from polarnet_ms.data.keysteps import discover_keysteps, match_waypoints


def _trace(segments):
    """segments: list of (frames, moving, gripper_open) -> velocities (T, 7), open (T,)."""
    vel, grip = [], []
    for frames, moving, is_open in segments:
        vel += [np.full(7, 0.5 if moving else 0.0)] * frames
        grip += [float(is_open)] * frames
    return np.array(vel), np.array(grip)


def test_stops_and_gripper_changes_are_keysteps():
    vel, grip = _trace([(1, False, 1), (10, True, 1), (1, False, 1), (1, False, 0), (10, True, 0), (1, False, 0)])
    # Frame 11 (arrival) is not a stop: the gripper changes at the next frame, which is the keystep.
    assert discover_keysteps(vel, grip) == [0, 12, 23]


def test_refractory_buffer_suppresses_consecutive_stops():
    vel, grip = _trace([(1, False, 1), (8, True, 1), (6, False, 1), (8, True, 1), (1, False, 1)])
    # A stop at 9 blocks the next 4 frames; the arm still resting at 14 counts again.
    assert discover_keysteps(vel, grip) == [0, 9, 14, 23]
    vel, grip = _trace([(1, False, 1), (8, True, 1), (5, False, 1), (8, True, 1), (1, False, 1)])
    assert discover_keysteps(vel, grip) == [0, 9, 22]


def test_last_two_consecutive_keysteps_keep_the_later():
    vel, grip = _trace([(1, False, 1), (8, True, 1), (1, False, 1), (1, False, 0)])
    keys = discover_keysteps(vel, grip)
    assert keys[-1] == 10 and 9 not in keys


def test_waypoint_cross_check_counts_matches_and_extras():
    check = match_waypoints([0, 20, 35, 50], arrivals=[20, 40], settled=[20, 48])
    assert check == dict(waypoints=2, matched=2, extra_keysteps=1)  # 35 lies before waypoint 2's window
