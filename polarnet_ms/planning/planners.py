"""Joint-space planners: straight joint line, RRT-Connect with shortcutting, Cartesian line.

Paths are (N, 9) arrays of Panda configurations (7 arm joints + 2 fingers, fingers constant).
All randomness comes from the ``numpy.random.Generator`` passed in (seeded from the episode).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import sapien

from .kinematics import ARM_DOF, PandaKinematics

PathFree = Callable[[np.ndarray], bool]    # (N, 9) polyline -> collision-free?


def joint_line(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    return np.stack([start, goal])


def rrt_connect(start: np.ndarray, goal: np.ndarray, path_free: PathFree, sample: Callable[[], np.ndarray],
                step: float = 0.15, max_iterations: int = 3000) -> np.ndarray | None:
    """Bidirectional RRT (Kuffner & LaValle 2000) in the 7-D arm space; None if it gives up.
    Every new edge (up to ``step`` rad long) must pass ``path_free`` (which densifies it), not only its
    end node, so the tree never jumps through a thin obstacle. Randomness is all in ``sample``."""
    trees = [([start], [-1]), ([goal], [-1])]  # (nodes, parent indices)

    def nearest(tree, q):
        nodes = np.asarray(tree[0])[:, :ARM_DOF]
        return int(np.argmin(np.linalg.norm(nodes - q[:ARM_DOF], axis=1)))

    def extend(tree, target) -> tuple[str, int]:
        i = nearest(tree, target)
        q_near = tree[0][i]
        delta = target - q_near
        dist = np.linalg.norm(delta[:ARM_DOF])
        q_new = target if dist <= step else q_near + delta * (step / dist)
        if not path_free(np.stack([q_near, q_new])):
            return "trapped", i
        tree[0].append(q_new)
        tree[1].append(i)
        return ("reached" if dist <= step else "advanced"), len(tree[0]) - 1

    def branch(tree, i):
        out = []
        while i != -1:
            out.append(tree[0][i])
            i = tree[1][i]
        return out

    for it in range(max_iterations):
        a, b = trees[it % 2], trees[(it + 1) % 2]
        status, i_new = extend(a, sample())
        if status == "trapped":
            continue
        target = a[0][i_new]
        while True:
            status_b, j = extend(b, target)
            if status_b != "advanced":
                break
        if status_b == "reached":
            path_a, path_b = branch(a, i_new)[::-1], branch(b, j)
            path = path_a + path_b[1:]
            if a is trees[1]:
                path = path[::-1]
            return np.stack(path)
    return None


def shortcut(path: np.ndarray, path_free: PathFree, rng: np.random.Generator, tries: int = 60) -> np.ndarray:
    """Random shortcutting: replace sub-paths by straight segments where those are free."""
    path = list(path)
    for _ in range(tries):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False))
        if j - i < 2:
            continue
        if path_free(np.stack([path[i], path[j]])):
            path = path[: i + 1] + path[j:]
    return np.stack(path)


def cartesian_line(kin: PandaKinematics, start_q: np.ndarray, goal: sapien.Pose, rng: np.random.Generator,
                   step: float = 0.01, rot_step: float = 0.05, max_joint_jump: float = 0.25) -> np.ndarray | None:
    """Straight TCP line (position lerp, orientation slerp) by chained IK, a waypoint every ``step``
    metres and every ``rot_step`` radians of hand rotation; None if it breaks."""
    start = kin.tcp_pose(start_q)
    q0, q1 = np.asarray(start.q, dtype=np.float64), np.asarray(goal.q, dtype=np.float64)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    omega = np.arccos(np.clip(np.dot(q0, q1), -1.0, 1.0))                  # half the rotation angle
    n = max(2, int(np.ceil(np.linalg.norm(goal.p - start.p) / step)) + 1, int(np.ceil(2 * omega / rot_step)) + 1)
    path, q = [start_q], start_q
    for t in np.linspace(0.0, 1.0, n)[1:]:
        quat = q0 if omega < 1e-6 else (np.sin((1 - t) * omega) * q0 + np.sin(t * omega) * q1) / np.sin(omega)
        pose = sapien.Pose(p=(1 - t) * start.p + t * goal.p, q=quat / np.linalg.norm(quat))
        nxt = kin.solve(pose, q, rng, restarts=0, max_iterations=1000)
        if nxt is None or np.max(np.abs(nxt[:ARM_DOF] - q[:ARM_DOF])) > max_joint_jump:
            return None
        path.append(nxt)
        q = nxt
    return np.stack(path)
