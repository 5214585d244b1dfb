"""One evaluation episode, as PolarNet's evaluation runs it on RLBench.

At most ``max_steps`` keysteps. Each step: observe (render) if the agent needs it, ask for an action
(PerAct's 9 numbers: a TCP pose, a gripper state and an ignore-collisions flag), check its position
against the workspace (RLBench's strict inequalities), reach the pose keeping the previous gripper
state, re-try the move while it ends more than 5 cm away (PolarNet's ``Mover``, at most ``max_tries``),
then actuate the gripper if the requested state differs (an opening is followed by RLBench's 0.5 s for
objects to drop). Success at any moment ends the episode. A target outside the workspace or a planning
failure ends it as a failure at once: no more physics runs, as RLBench's ``InvalidActionError`` ends
the episode. Only an agent that stops by itself (the expert out of waypoints) gets RLBench's
demo-time 10 more steps (0.5 s) before the final check.

Every agent's pose is reached by :func:`reach_pose`, RLBench's ``EndEffectorPoseViaPlanning``
(``rlbench/action_modes/arm_action_modes.py``): ``arm.get_path`` plans a straight Cartesian line first
and a sampling-based path only when no linear path exists, then the path is timed (toppra) and tracked.
``collisions``:
- ``check`` (default): a move whose action does not set the flag is collision-checked (coal, the task's
  margin applied in full; bodies the arm or what it holds touches are left out, a body already inside
  the margin keeps the clearance it has); when no checked plan exists, or toppra cannot time it, it
  plans once more without checks (counted as a collision retry). A move whose action sets the flag is
  planned unchecked, as RLBench's per-action ``ignore_collisions``;
- ``ignore``: nothing is checked, as PolarNet's published evaluation (``collision_checking=False``).
The scripted expert with its per-waypoint flags (``expert-scripted``: how the demos were made) keeps
its declared straight-line and collision settings instead.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np

from polarnet_ms.data.episode import CAMERAS, TABLE_TOP_Z
from polarnet_ms.planning.executor import ArmExecutor, PlanningError, planner_rng
from polarnet_ms.planning.timing import TimingError
from polarnet_ms.random_streams import Stream, stream_rng
from polarnet_ms.sim.base_env import WORKSPACE_X, WORKSPACE_Y

# RLBench's action check: the workspace extent + 0.2 m in x and y, z from the table up to 1 m above.
ACTION_X = (WORKSPACE_X[0] - 0.2, WORKSPACE_X[1] + 0.2)
ACTION_Y = (WORKSPACE_Y[0] - 0.2, WORKSPACE_Y[1] + 0.2)
ACTION_Z = (TABLE_TOP_Z, TABLE_TOP_Z + 1.0)
SETTLE_STEPS = 10          # control steps (0.5 s, RLBench's 10 scene steps) after an agent stops, before the last check
REACHED_TOLERANCE = 0.05   # m: PolarNet re-tries a move that ends farther than this from its target


@dataclass(frozen=True)
class EpisodeConfig:
    max_steps: int = 25
    max_tries: int = 10            # PolarNet's Mover: attempts per step while > 5 cm off
    cameras: tuple[str, ...] = CAMERAS
    camera_perturb: float = 0.0    # PolarNet robustness factor F: +-F cm, +-5F deg on static cameras
    instruction: str = "random"    # "random" paraphrase per episode (PolarNet) or "first" (PerAct)
    collisions: str = "check"      # check | ignore (see the module docstring)


COLLISION_MODES = ("check", "ignore")
# Bumped when the execution changes what an episode's outcome can be; a run directory written by another
# version is not resumed. 2: 9-number actions, RLBench's end at a failure, exact margin, 0.5 s release.
EXECUTION_VERSION = 2


def episode_instruction(instructions: list[str], seed: int, how: str) -> str:
    if how == "first":
        return instructions[0]
    return instructions[int(stream_rng(seed, Stream.INSTRUCTION).integers(len(instructions)))]


def _inside_workspace(p: np.ndarray) -> bool:
    """RLBench's ``check_target_in_workspace``: strictly inside, a target on a bound is outside."""
    return ACTION_X[0] < p[0] < ACTION_X[1] and ACTION_Y[0] < p[1] < ACTION_Y[1] and ACTION_Z[0] < p[2] < ACTION_Z[1]


def make_executor(env, seed: int) -> ArmExecutor:
    """The evaluator's executor: the episode's planner generator and the exact-margin collision rule."""
    return ArmExecutor(env, planner_rng(seed), exact_margin=True)


def _timing_fails_planning(move):
    """Run a last-resort move: toppra failing to time it is then a planning failure of the episode."""
    try:
        return move()
    except TimingError as exc:
        raise PlanningError("timing", str(exc)) from exc


def reach_pose(executor: ArmExecutor, pose, collisions: str, ignore_collisions: bool = False):
    """Every agent's move: RLBench's linear-first planning in ``collisions`` mode (module docstring);
    ``ignore_collisions``: the action's flag (unchecked in either mode).
    Returns (MoveReport, collision retries 0/1, linear fallbacks 0)."""
    unchecked = lambda: executor.move_to(pose, True, stop_on_success=True, linear_first=True)  # noqa: E731
    if collisions == "ignore" or ignore_collisions:
        return _timing_fails_planning(unchecked), 0, 0
    try:
        return executor.move_to(pose, False, stop_on_success=True, linear_first=True), 0, 0
    except (PlanningError, TimingError):
        return _timing_fails_planning(unchecked), 1, 0


def scripted_move(executor: ArmExecutor, action):
    """The demo-time expert's move with its declared flags: a straight line with no continuous IK is
    reached in joint space instead, a blocked (or untimeable) checked move is retried without checks
    (each counted)."""
    try:
        return executor.move_to(action.pose, action.ignore_collisions, action.linear, stop_on_success=True), 0, 0
    except (PlanningError, TimingError) as exc:
        if getattr(exc, "reason", None) == "linear":
            return _timing_fails_planning(lambda: executor.move_to(action.pose, action.ignore_collisions, False,
                                                       stop_on_success=True)), 0, 1
        if action.ignore_collisions:
            if isinstance(exc, TimingError):
                raise PlanningError("timing", str(exc)) from exc
            raise
        move = _timing_fails_planning(lambda: executor.move_to(action.pose, True, action.linear, stop_on_success=True))
        return move, 1, 0


TIME_PARTS = ("policy", "planning", "simulation", "rendering")  # where an episode's time goes (s)


@dataclass
class EpisodeResult:
    """One evaluation episode's outcome; :meth:`row` is its line in ``rows.jsonl`` (these keys, in this order).

    Move counts: ``moves`` by planner (linear, line, rrt), ``collision_retries`` (checked moves planned
    again unchecked), ``move_retries`` (PolarNet's re-tries while > 5 cm off), ``flagged_moves`` (moves
    whose action set ignore-collisions), ``start_in_margin`` (checked plans starting inside the margin of
    a body they do not touch) and ``start_blocked`` (checked plans whose start the checked world still
    reports in collision, so only the unchecked retry can move). An episode that ended without an outcome
    (an exception, a dead worker) is a result with only its task, seed and reason."""
    task: str
    seed: int
    variation: int | None = None
    instruction: str | None = None
    success: bool = False
    reason: str = ""
    keysteps: int = 0
    collision_retries: int = 0
    move_retries: int = 0
    linear_fallbacks: int = 0
    flagged_moves: int = 0
    start_in_margin: int = 0
    start_blocked: int = 0
    moves: dict = field(default_factory=dict)
    wall_s: float = 0.0
    time_s: dict = field(default_factory=lambda: dict.fromkeys(TIME_PARTS, 0.0))

    def row(self) -> dict:
        return asdict(self)


def run_episode(env, agent, task: str, seed: int, cfg: EpisodeConfig) -> dict:
    """Returns the episode's result row (:class:`EpisodeResult`): success, reason, keysteps used, move
    counts, and time per component (s)."""
    base = env.unwrapped
    clock = dict.fromkeys(TIME_PARTS, 0.0)
    start = time.perf_counter()

    def ended(result: EpisodeResult) -> dict:
        result.wall_s, result.time_s = time.perf_counter() - start, {k: round(v, 4) for k, v in clock.items()}
        return result.row()

    env.reset(seed=seed)
    if cfg.camera_perturb:
        base.perturb_static_cameras(stream_rng(seed, Stream.CAMERA_PERTURBATION), cfg.camera_perturb)
    instruction = episode_instruction(type(base).instructions(base.variation), seed, cfg.instruction)
    result = EpisodeResult(task, seed, base.variation, instruction)
    if not base.reset_feasible:  # RLBench would have raised at reset: not the policy's failure
        result.reason = "reset_infeasible"
        return ended(result)
    agent.reset(env, task, instruction)
    executor = make_executor(env, seed)
    clock["simulation"] += time.perf_counter() - start
    reason, steps, failed = "max_steps", 0, False
    moves = Counter()  # planner -> moves it planned: linear (straight line), line (joint line), rrt
    for steps in range(1, cfg.max_steps + 1):
        keystep = None
        if agent.needs_observation:
            t = time.perf_counter()
            keystep = base.capture(1.0 if executor.gripper_target > 0.95 else 0.0, cameras=cfg.cameras)
            clock["rendering"] += time.perf_counter() - t
        t = time.perf_counter()
        action = agent.act(env, keystep, steps - 1)
        clock["policy"] += time.perf_counter() - t
        if action is None:
            reason = "agent_stopped"
            break
        if not _inside_workspace(np.asarray(action.pose.p)):
            reason, failed = "invalid_action", True
            break
        try:
            for attempt in range(cfg.max_tries):
                if action.scripted:
                    report, retried, fell_back = scripted_move(executor, action)
                else:
                    report, retried, fell_back = reach_pose(executor, action.pose, cfg.collisions,
                                                            action.ignore_collisions)
                result.collision_retries += retried
                result.linear_fallbacks += fell_back
                result.flagged_moves += bool(action.ignore_collisions)
                moves[report.planner] += 1
                clock["planning"] += (report.timings_ms["plan"] + report.timings_ms["timing"]) / 1e3
                clock["simulation"] += report.timings_ms["execute"] / 1e3
                if executor.success_seen or report.tcp_error <= REACHED_TOLERANCE:
                    break
                result.move_retries += 1
        except PlanningError as exc:
            reason, failed = f"planning_{exc.reason}", True
            break
        if executor.success_seen:
            break
        if action.gripper is not None and abs(action.gripper - executor.gripper_target) > 1e-6:
            t = time.perf_counter()
            executor.actuate_gripper(action.gripper)
            clock["simulation"] += time.perf_counter() - t
        if executor.success_seen:
            break
    if reason == "agent_stopped" and not executor.success_seen:
        # RLBench's demo check: 10 more scene steps when the waypoints ran out without success. A failure
        # (invalid action, no plan) ends the episode where it is, as RLBench's InvalidActionError does;
        # after the last keystep (max_steps) RLBench's evaluation loop simply ends.
        t = time.perf_counter()
        for _ in range(SETTLE_STEPS):
            executor.step(executor.qpos())
            if executor.success_seen:
                break
        clock["simulation"] += time.perf_counter() - t
    result.success = executor.success_seen and not failed
    result.reason, result.keysteps, result.moves = "success" if result.success else reason, steps, dict(moves)
    result.start_in_margin = executor.start_checks["in_margin"]
    result.start_blocked = executor.start_checks["blocked"]
    return ended(result)
