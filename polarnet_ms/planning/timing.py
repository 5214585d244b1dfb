"""Time-optimal path parameterisation (toppra) under the Panda's joint velocity/acceleration limits."""

from __future__ import annotations

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

toppra.setup_logging("WARNING")

# Franka Emika Panda datasheet limits for joints 1..7 (rad/s, rad/s^2).
PANDA_VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
PANDA_ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])


class TimingError(RuntimeError):
    """toppra could not time a path: no feasible parameterisation, or toppra failed on the path.
    A RuntimeError as before (demo_gen records it as a crashed attempt); the evaluator treats it as a
    planning failure (``eval.harness``)."""


def _densify(path: np.ndarray, resolution: float = 0.05) -> np.ndarray:
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution)))
        out.extend(a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:])
    return np.stack(out)


def time_parameterize(path: np.ndarray, dt: float, velocity_scale: float = 0.5,
                      acceleration_scale: float = 0.5) -> np.ndarray:
    """Resample a joint polyline (N, 7) into positions every ``dt`` seconds, (T, 7), respecting limits.

    The scales leave head-room for the PD controller's tracking lag.
    """
    path = _densify(np.asarray(path, dtype=np.float64))
    if len(path) < 2 or np.max(np.abs(path[-1] - path[0])) < 1e-6 and len(path) == 2:
        return path[-1:].copy()
    # remove repeated points (toppra needs strictly increasing path positions)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    path = np.concatenate([path[:1], path[1:][seg > 1e-9]])
    if len(path) < 2:
        return path[-1:].copy()
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    ss /= ss[-1]
    vlim = np.stack([-PANDA_VELOCITY_LIMITS, PANDA_VELOCITY_LIMITS], axis=1) * velocity_scale
    alim = np.stack([-PANDA_ACCELERATION_LIMITS, PANDA_ACCELERATION_LIMITS], axis=1) * acceleration_scale
    try:
        spline = toppra.SplineInterpolator(ss, path)
        instance = toppra.algorithm.TOPPRA(
            [toppra.constraint.JointVelocityConstraint(vlim), toppra.constraint.JointAccelerationConstraint(alim)],
            spline, parametrizer="ParametrizeConstAccel")
        trajectory = instance.compute_trajectory(0, 0)
    except Exception as exc:  # noqa: BLE001 - whatever toppra raises on a path, the path cannot be timed
        raise TimingError(f"toppra failed on the path ({type(exc).__name__}: {exc})") from exc
    if trajectory is None:
        raise TimingError("toppra found no feasible time parameterisation")
    times = np.arange(0.0, trajectory.duration + dt, dt)
    times[-1] = min(times[-1], trajectory.duration)
    out = trajectory(times)
    out[-1] = path[-1]
    return out
