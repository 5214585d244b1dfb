"""RLBench's ``_feasible`` check: can the planner reach every expert waypoint, ignoring collisions?

Used at reset to re-sample a task placement whose waypoints are out of reach (RLBench retries
``init_episode`` up to 40 times). Waypoints are chained: each is solved from the previous
solution, and ``linear`` ones must admit a continuous straight-line IK path.
"""

from __future__ import annotations

import numpy as np

from .kinematics import PandaKinematics
from .planners import cartesian_line


def waypoints_reachable(kin: PandaKinematics, start_q: np.ndarray, waypoints, rng: np.random.Generator) -> bool:
    q = start_q
    for wp in waypoints:
        if wp.linear:
            path = cartesian_line(kin, q, wp.pose, rng)
            if path is None:
                return False
            q = path[-1]
        else:
            solved = kin.solve(wp.pose, q, rng)
            if solved is None:
                return False
            q = solved
    return True
