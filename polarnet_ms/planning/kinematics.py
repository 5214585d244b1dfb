"""Panda inverse/forward kinematics on SAPIEN's pinocchio model, with restarts and joint limits.

SAPIEN's CLIK solver ignores joint limits: every solution is wrapped by 2*pi into range and rejected
if it is still outside. Poses here are ``sapien.Pose`` in the world frame (SAPIEN's wxyz order).
"""

from __future__ import annotations

import numpy as np
import sapien

ARM_DOF = 7


class PandaKinematics:
    def __init__(self, robot, tcp_link: str = "panda_hand_tcp"):
        """``robot`` is a ManiSkill ``Articulation`` (single env)."""
        self.robot = robot
        self.model = robot.create_pinocchio_model()
        self.link_names = [link.name for link in robot.get_links()]
        self.tcp_index = self.link_names.index(tcp_link)
        limits = robot.get_qlimits()[0].cpu().numpy()  # (9, 2) rad / m
        self.lower, self.upper = limits[:, 0].astype(np.float64), limits[:, 1].astype(np.float64)
        self.mask = np.array([1] * ARM_DOF + [0] * (len(self.lower) - ARM_DOF), dtype=np.int32)

    @property
    def base_pose(self) -> sapien.Pose:
        return self.robot.pose.sp

    def within_limits(self, q: np.ndarray) -> bool:
        arm = q[:ARM_DOF]
        return bool(np.all(arm >= self.lower[:ARM_DOF] - 1e-6) and np.all(arm <= self.upper[:ARM_DOF] + 1e-6))

    def _wrap_into_limits(self, q: np.ndarray) -> np.ndarray | None:
        q = q.copy()
        for j in range(ARM_DOF):
            while q[j] > self.upper[j]:
                q[j] -= 2 * np.pi
            while q[j] < self.lower[j]:
                q[j] += 2 * np.pi
        return q if self.within_limits(q) else None

    def link_poses(self, q: np.ndarray) -> list[sapien.Pose]:
        """World poses of every robot link at configuration ``q`` (9,)."""
        self.model.compute_forward_kinematics(np.asarray(q, dtype=np.float64))
        base = self.base_pose
        return [base * self.model.get_link_pose(i) for i in range(len(self.link_names))]

    def tcp_pose(self, q: np.ndarray) -> sapien.Pose:
        self.model.compute_forward_kinematics(np.asarray(q, dtype=np.float64))
        return self.base_pose * self.model.get_link_pose(self.tcp_index)

    def random_configuration(self, rng: np.random.Generator, like: np.ndarray) -> np.ndarray:
        q = like.copy()
        q[:ARM_DOF] = rng.uniform(self.lower[:ARM_DOF], self.upper[:ARM_DOF])
        return q

    def solve(self, target: sapien.Pose, seed_q: np.ndarray, rng: np.random.Generator,
              restarts: int = 8, accept=None, max_iterations: int = 200,
              extra_restarts: int = 24) -> np.ndarray | None:
        """IK for the TCP at world pose ``target``; first tries ``seed_q``, then random restarts.

        Returns the in-limits solution closest to ``seed_q`` (arm joints only) among those that
        ``accept(q)`` allows (e.g. collision-free), or None. Fingers keep ``seed_q``'s values.
        While none is found after ``restarts``, up to ``extra_restarts`` more are tried: near the edge
        of reach most random starts converge outside the limits or not at all (push_buttons seed 2008:
        0 of 8 did, for a pose that 20 of 20 longer searches reached).
        """
        local = self.base_pose.inv() * target
        best, best_dist = None, np.inf
        for i in range(1 + restarts + (extra_restarts if restarts else 0)):
            if i > restarts and best is not None:
                break
            start = seed_q if i == 0 else self.random_configuration(rng, seed_q)
            q, ok, _err = self.model.compute_inverse_kinematics(
                self.tcp_index, local, initial_qpos=np.asarray(start, dtype=np.float64),
                active_qmask=self.mask, max_iterations=max_iterations)
            if not ok:
                continue
            q = self._wrap_into_limits(np.asarray(q, dtype=np.float64))
            if q is None:
                continue
            q[ARM_DOF:] = seed_q[ARM_DOF:]
            if accept is not None and not accept(q):
                continue
            dist = float(np.linalg.norm(q[:ARM_DOF] - seed_q[:ARM_DOF]))
            if dist < best_dist:
                best, best_dist = q, dist
            if i == 0 and dist < 0.5:  # the solution continuous with the current state: take it
                break
        return best
