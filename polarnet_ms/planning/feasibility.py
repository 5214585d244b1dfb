"""RLBench's ``_feasible`` check: can the planner reach every expert waypoint, ignoring collisions?

Used at reset to re-sample a task placement whose waypoints are out of reach (RLBench retries
``init_episode`` up to 40 times). Waypoints are chained: each is solved from the previous
solution, and ``linear`` ones must admit a continuous straight-line IK path.

A task whose later waypoints are only predicted at reset (they follow a carried object's pose in
the hand, known once it is held) can ask for a margin: every solution must then keep
``joint_margin`` rad from the joint limits, and each waypoint must stay reachable when moved
``reach_margin`` m further from the robot base (horizontally), so that a small error in the
prediction does not put the real pose out of reach.
"""

from __future__ import annotations

import numpy as np
import sapien

from .kinematics import ARM_DOF, PandaKinematics
from .planners import cartesian_line


def waypoints_reachable(kin: PandaKinematics, start_q: np.ndarray, waypoints, rng: np.random.Generator,
                        joint_margin: float = 0.0, reach_margin: float = 0.0) -> bool:
    lower, upper = kin.lower[:ARM_DOF] + joint_margin, kin.upper[:ARM_DOF] - joint_margin
    clear = lambda q: bool(np.all(q[:ARM_DOF] >= lower) and np.all(q[:ARM_DOF] <= upper))  # noqa: E731
    q = start_q
    for wp in waypoints:
        if wp.linear:
            path = cartesian_line(kin, q, wp.pose, rng)
            if path is None or (joint_margin and not all(clear(p) for p in path)):
                return False
            q = path[-1]
        else:
            solved = kin.solve(wp.pose, q, rng, accept=clear if joint_margin else None)
            if solved is None:
                return False
            q = solved
        if reach_margin and kin.solve(_further_out(kin, wp.pose, reach_margin), q, rng) is None:
            return False
    return True


def _further_out(kin: PandaKinematics, pose: sapien.Pose, distance: float) -> sapien.Pose:
    """``pose`` moved ``distance`` m horizontally away from the robot base."""
    radial = np.asarray(pose.p - kin.base_pose.p, dtype=np.float64)
    radial[2] = 0.0
    return sapien.Pose(p=pose.p + distance * radial / max(np.linalg.norm(radial), 1e-9), q=pose.q)
