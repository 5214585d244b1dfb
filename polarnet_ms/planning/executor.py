"""Reach a TCP pose in the live env: IK -> collision-checked plan -> toppra timing -> PD tracking.

One :class:`ArmExecutor` per env; used by both the demo generator and the evaluator so that a
demo and an evaluation step reach a pose the same way. It only calls ``env.step`` (pd_joint_pos
actions: 7 joint targets + a gripper value normalised to [-1, 1]); callers that record a
trajectory wrap the env.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sapien

from ..maniskill_structs import rigid_body
from ..random_streams import Stream, stream_rng
from .collision import CollisionWorld
from .kinematics import ARM_DOF, PandaKinematics
from .planners import cartesian_line, joint_line, rrt_connect, shortcut
from .timing import time_parameterize

FINGER_RANGE = (-0.01, 0.04)   # pd_joint_pos maps the gripper action [-1, 1] onto this (m per finger)
HOLD_STEPS = 10                # control steps allowed to settle at the end of a trajectory
SETTLED_RAD = 0.01
GRIPPER_STEPS = 12             # control steps for a gripper actuation (fingers move ~0.1 m/s)
RELEASE_S = 0.5                # RLBench's Discrete gripper: 10 more scene steps of 50 ms after opening, objects drop
CLEARANCE_SLACK = 1e-3         # m: a body already inside the margin at a move's start keeps its clearance less this


def planner_rng(seed: int) -> np.random.Generator:
    """The planner's generator for an episode: derived from its seed, independent of the scene draws."""
    return stream_rng(seed, Stream.PLANNER)


class PlanningError(RuntimeError):
    """No path to a requested pose; ``reason`` is one of ik, collision_ik, plan, linear."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass
class MoveReport:
    planner: str                      # line | rrt | linear | none
    tcp_error: float                  # metres, reached TCP vs requested
    timings_ms: dict = field(default_factory=dict)
    settle_steps: int = 0             # control steps holding the goal after the timed path ended
    gripper_steps: int = 0            # control steps spent actuating the gripper after arriving


def gripper_action(open_amount: float) -> float:
    """Open amount in [0, 1] -> normalised pd_joint_pos gripper value in [-1, 1].

    ``a > 0`` targets ``a * 0.04`` m per finger (RLBench's open amount); ``a == 0`` (close) targets
    the lower end of the range so the fingers squeeze whatever they hold.
    """
    lo, hi = FINGER_RANGE
    metres = open_amount * hi if open_amount > 0 else lo
    return float(np.clip(2 * (metres - lo) / (hi - lo) - 1, -1.0, 1.0))


class ArmExecutor:
    def __init__(self, env, rng: np.random.Generator, margin: float | None = None, velocity_scale: float = 0.5,
                 lookahead_steps: int = 1, exact_margin: bool = False):
        """``margin``: clearance (m) collision checks keep; by default the task's ``planning_margin``.

        ``exact_margin`` (the evaluator's rule; demo_gen keeps the old one, so its demos stay as they were):
        the broad phase applies the margin too (see :class:`CollisionWorld`'s ``inflate``), bodies that the
        arm *or what it holds* touches where a checked move starts are left out (RLBench), and a body
        already closer than the margin there, untouched, keeps the clearance it has (less 1 mm) for that
        move. Without it such a start counts as in collision, so no checked plan can leave it.
        ``start_checks`` counts, over checked plans: ``in_margin`` (starts inside the margin of a body not
        touched) and ``blocked`` (starts the checked world still reports in collision: no checked plan)."""
        self.env = env
        self.base = env.unwrapped
        margin = getattr(self.base, "planning_margin", 0.01) if margin is None else margin
        self.robot = self.base.agent.robot
        self.kin = PandaKinematics(self.robot)
        self.srdf = Path(self.base.agent.urdf_path).with_suffix(".srdf")
        self.rng, self.margin = rng, margin
        self.velocity_scale, self.lookahead = velocity_scale, lookahead_steps
        self.gripper_target = 1.0  # open amount last commanded
        self.dt = 1.0 / self.base.control_freq
        self.release_steps = int(round(RELEASE_S / self.dt))  # control steps held after an opening
        self.success_seen = False
        self.exact_margin = exact_margin
        self.start_checks = Counter()

    # ----- state -----------------------------------------------------------------------------
    def qpos(self) -> np.ndarray:
        return self.robot.get_qpos()[0].cpu().numpy().astype(np.float64)

    def held_objects(self) -> list:
        """Rigid components of the task's graspable actors now held between the fingers."""
        agent = self.base.agent
        return [rigid_body(obj) for obj in self.base.graspable() if bool(agent.is_grasping(obj)[0])]

    def world(self, ignore_touching: bool = True) -> CollisionWorld:
        """The collision world for a checked plan from the current configuration (``exact_margin``: see
        ``__init__``); counts the start in ``start_checks``."""
        held, q = self.held_objects(), self.qpos()
        make = lambda **kw: CollisionWorld(self.robot, self.kin, self.srdf, self.margin, held=held,  # noqa: E731
                                           inflate=self.exact_margin, **kw)
        world = make()
        if self.exact_margin:
            touched, near = world.start_contacts(q)
            self.start_checks["in_margin"] += bool(near)
            if ignore_touching and (touched or near):
                world = make(ignored=touched, relaxed={c: max(0.0, d - CLEARANCE_SLACK) for c, d in near.items()})
        elif ignore_touching:
            # RLBench: shapes already in contact with the arm are ignored while planning.
            touching = world.touching(q)
            if touching:
                world = make(ignored=touching)
        self.start_checks["blocked"] += world.in_collision(q)
        return world

    # ----- motion ------------------------------------------------------------------------------
    def plan(self, target: sapien.Pose, ignore_collisions: bool = False, linear: bool = False,
             linear_first: bool = False):
        """Return (joint path (N, 9), planner name). Raises PlanningError.

        ``linear``: a straight Cartesian line or nothing (an expert's declared move). ``linear_first``:
        RLBench's ``arm.get_path`` -- the straight line when it has continuous IK (and, with collision
        checks, is free), else a joint-space plan (joint line, else RRT-Connect)."""
        start = self.qpos()
        world = None if ignore_collisions else self.world()
        if linear or linear_first:
            path = cartesian_line(self.kin, start, target, self.rng)
            free = path is not None and (world is None or world.path_free(path))
            if free:
                return path, "linear"
            if linear:
                if path is None:
                    raise PlanningError("linear", "no continuous IK along the straight line")
                raise PlanningError("plan", "the straight line is blocked")
        accept = None if world is None else (lambda q: not world.in_collision(q))
        goal = self.kin.solve(target, start, self.rng, accept=accept)
        if goal is None:
            reason = "ik" if self.kin.solve(target, start, self.rng) is None else "collision_ik"
            raise PlanningError(reason, f"no {'collision-free ' if reason == 'collision_ik' else ''}IK solution")
        path = joint_line(start, goal)
        if world is None or world.path_free(path):
            return path, "line"
        sample = lambda: self.kin.random_configuration(self.rng, start)  # noqa: E731
        found = rrt_connect(start, goal, world.path_free, sample)
        if found is None:
            raise PlanningError("plan", "RRT-Connect found no collision-free path")
        path = shortcut(found, world.path_free, self.rng)
        if not world.path_free(path):  # the path is validated as a whole before it runs
            raise PlanningError("plan", "the planned path is not collision-free")
        return path, "rrt"

    def step(self, arm_q: np.ndarray) -> None:
        action = np.concatenate([arm_q[:ARM_DOF], [gripper_action(self.gripper_target)]]).astype(np.float32)
        _, _, terminated, _, info = self.env.step(action)
        self.success_seen = self.success_seen or bool(np.asarray(info["success"]).any())

    def move_to(self, target: sapien.Pose, ignore_collisions: bool = False, linear: bool = False,
                stop_on_success: bool = False, linear_first: bool = False) -> MoveReport:
        t0 = time.perf_counter()
        path, planner = self.plan(target, ignore_collisions, linear, linear_first)
        t1 = time.perf_counter()
        trajectory = time_parameterize(path[:, :ARM_DOF], self.dt, self.velocity_scale, self.velocity_scale)
        t2 = time.perf_counter()
        for i in range(len(trajectory)):
            # command slightly ahead: pd_joint_pos lags ~0.1 s * velocity behind its target
            self.step(trajectory[min(i + self.lookahead, len(trajectory) - 1)])
            if stop_on_success and self.success_seen:
                break
        goal = trajectory[-1]
        settle_steps = 0
        for _ in range(HOLD_STEPS):
            if np.max(np.abs(self.qpos()[:ARM_DOF] - goal)) < SETTLED_RAD or (stop_on_success and self.success_seen):
                break
            self.step(goal)
            settle_steps += 1
        t3 = time.perf_counter()
        reached = self.kin.tcp_pose(self.qpos())
        return MoveReport(planner, float(np.linalg.norm(reached.p - target.p)),
                          dict(plan=(t1 - t0) * 1e3, timing=(t2 - t1) * 1e3, execute=(t3 - t2) * 1e3),
                          settle_steps=settle_steps)

    def execute_waypoint(self, waypoint, stop_on_success: bool = False) -> MoveReport:
        """Reach a task :class:`~polarnet_ms.sim.waypoints.Waypoint`, then apply its gripper action."""
        report = self.move_to(waypoint.pose, waypoint.ignore_collisions, waypoint.linear, stop_on_success)
        if waypoint.gripper is not None and not (stop_on_success and self.success_seen):
            report.gripper_steps = self.actuate_gripper(waypoint.gripper)
        return report

    def actuate_gripper(self, open_amount: float) -> int:
        """Drive the fingers to ``open_amount`` holding the arm still; returns control steps used."""
        opening = open_amount > self.gripper_target
        self.gripper_target = float(open_amount)
        hold = self.qpos()[:ARM_DOF]
        previous = self.qpos()[ARM_DOF:]
        steps = 0
        for _ in range(GRIPPER_STEPS):
            self.step(hold)
            steps += 1
            fingers = self.qpos()[ARM_DOF:]
            if steps >= 3 and np.max(np.abs(fingers - previous)) < 2e-4:
                break
            previous = fingers
        if opening:
            for _ in range(self.release_steps):
                self.step(hold)
                steps += 1
        return steps
