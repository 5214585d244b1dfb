"""Planning stack: IK limits, coal collisions, replanning around obstacles, toppra limits."""

import numpy as np
import pytest
import sapien

from polarnet_ms.planning.collision import CollisionWorld
from polarnet_ms.planning.kinematics import ARM_DOF, PandaKinematics
from polarnet_ms.planning.planners import cartesian_line, joint_line, rrt_connect, shortcut
from polarnet_ms.planning.timing import PANDA_ACCELERATION_LIMITS, PANDA_VELOCITY_LIMITS, time_parameterize
from polarnet_ms.sim.base_env import REST_QPOS
from polarnet_ms.sim.hand import TOP_DOWN


@pytest.fixture()
def robot_env(make_env):
    env = make_env("push_buttons")
    env.reset(seed=0)
    return env


def _srdf(env):
    from pathlib import Path

    return Path(env.unwrapped.agent.urdf_path).with_suffix(".srdf")


def test_ik_solutions_respect_joint_limits_and_reach_the_target(robot_env):
    kin = PandaKinematics(robot_env.unwrapped.agent.robot)
    rng = np.random.default_rng(0)
    reached = 0
    for _ in range(40):
        q = kin.random_configuration(rng, REST_QPOS)
        target = kin.tcp_pose(q)
        solution = kin.solve(target, REST_QPOS, rng)
        if solution is None:
            continue
        reached += 1
        assert np.all(solution[:ARM_DOF] >= kin.lower[:ARM_DOF] - 1e-6)
        assert np.all(solution[:ARM_DOF] <= kin.upper[:ARM_DOF] + 1e-6)
        np.testing.assert_allclose(kin.tcp_pose(solution).p, target.p, atol=2e-3)
    assert reached >= 30  # reachable by construction; restarts find most


def test_ik_wraps_or_rejects_out_of_limit_solutions(robot_env):
    kin = PandaKinematics(robot_env.unwrapped.agent.robot)
    q = REST_QPOS.copy()
    q[6] = 2.8  # joint 7 near its +2.897 limit
    over = q.copy()
    over[6] = 2.8 - 2 * np.pi  # the same pose, out of limits
    assert not kin.within_limits(over)
    wrapped = kin._wrap_into_limits(over)
    np.testing.assert_allclose(wrapped[6], 2.8)
    far = q.copy()
    far[3] = 0.5  # joint 4 must stay below -0.07: no 2 pi wrap brings it back
    assert kin._wrap_into_limits(far) is None


def test_coal_detects_a_known_collision(robot_env):
    base = robot_env.unwrapped
    kin = PandaKinematics(base.agent.robot)
    world = CollisionWorld(base.agent.robot, kin, _srdf(robot_env), margin=0.0)
    assert not world.in_collision(REST_QPOS)
    down = kin.solve(sapien.Pose(p=[0.3, 0.2, 0.70], q=TOP_DOWN.q), REST_QPOS, np.random.default_rng(0))
    assert down is not None and world.in_collision(down)  # 5 cm below the table top


def test_blocked_straight_path_is_replanned_around():
    import task_defs

    base = task_defs.task_class("push_buttons")(obs_mode="state", sim_backend="physx_cpu")  # own env: we add a wall
    base.reset(seed=0)
    kin = PandaKinematics(base.agent.robot)
    rng = np.random.default_rng(1)
    start = kin.solve(sapien.Pose(p=[0.25, 0.3, 0.85], q=TOP_DOWN.q), REST_QPOS, rng)
    goal = kin.solve(sapien.Pose(p=[0.25, -0.3, 0.85], q=TOP_DOWN.q), start, rng)
    builder = base.scene.create_actor_builder()
    builder.add_box_collision(half_size=[0.2, 0.03, 0.175])
    builder.initial_pose = sapien.Pose(p=[0.3, 0.0, 0.752 + 0.175])
    builder.build_static(name="test_wall")
    try:
        world = CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.01)
        assert not world.in_collision(start) and not world.in_collision(goal)
        assert not world.path_free(joint_line(start, goal))
        path = rrt_connect(start, goal, world.path_free, lambda: kin.random_configuration(rng, start))
        assert path is not None
        path = shortcut(path, world.path_free, rng)
        assert world.path_free(path)
        np.testing.assert_allclose(path[0], start)
        np.testing.assert_allclose(path[-1], goal)
    finally:
        base.close()


def _slab_world(resolution: float):
    """A thin wall in joint space: 0.45 < q0 < 0.51 is blocked except where q1 > 1.2 (a gap)."""
    def free(q):
        return not (0.45 < q[0] < 0.51 and q[1] <= 1.2)

    def path_free(path):
        for a, b in zip(path[:-1], path[1:]):
            n = max(1, int(np.ceil(np.max(np.abs(b[:7] - a[:7])) / resolution)))
            if not all(free(a + t * (b - a)) for t in np.linspace(0.0, 1.0, n + 1)):
                return False
        return True
    return free, path_free


def test_rrt_connect_checks_edges_not_only_nodes():
    """The wall (0.06 rad) is thinner than an RRT step (0.15 rad): checking only the new node lets the
    tree hop over it. Every edge is checked at 0.05 rad, so the path goes round through the gap."""
    _, path_free = _slab_world(0.05)
    _, fine = _slab_world(0.002)
    rng = np.random.default_rng(0)
    start, goal = np.zeros(9), np.zeros(9)
    goal[0] = 1.0

    def sample():
        q = np.zeros(9)
        q[:2] = rng.uniform([-0.5, -0.5], [1.5, 2.0])
        return q

    path = rrt_connect(start, goal, path_free, sample)
    assert path is not None and fine(path)
    assert max(q[1] for q in path) > 1.2                               # it used the gap
    assert not fine(joint_line(start, goal))


def test_cartesian_line_stays_on_the_line(robot_env):
    kin = PandaKinematics(robot_env.unwrapped.agent.robot)
    rng = np.random.default_rng(0)
    start = kin.solve(sapien.Pose(p=[0.3, 0.0, 0.9], q=TOP_DOWN.q), REST_QPOS, rng)
    goal = sapien.Pose(p=[0.3, 0.15, 0.9], q=TOP_DOWN.q)
    path = cartesian_line(kin, start, goal, rng)
    assert path is not None
    points = np.array([kin.tcp_pose(q).p for q in path])
    assert np.abs(points[:, 0] - 0.3).max() < 2e-3 and np.abs(points[:, 2] - 0.9).max() < 2e-3
    np.testing.assert_allclose(points[-1], goal.p, atol=2e-3)


def test_toppra_respects_velocity_and_acceleration_limits():
    dt, scale = 0.05, 0.5
    path = np.array([REST_QPOS[:7], REST_QPOS[:7] + [0.8, -0.5, 0.6, 0.4, -0.9, 0.7, 1.2], REST_QPOS[:7]])
    positions = time_parameterize(path, dt, scale, scale)
    np.testing.assert_allclose(positions[0], path[0], atol=1e-6)
    np.testing.assert_allclose(positions[-1], path[-1], atol=1e-6)
    velocity = np.diff(positions, axis=0) / dt
    acceleration = np.diff(velocity, axis=0) / dt
    assert np.all(np.abs(velocity) <= PANDA_VELOCITY_LIMITS * scale * 1.05)
    assert np.all(np.abs(acceleration) <= PANDA_ACCELERATION_LIMITS * scale * 1.1)
    assert len(positions) > 10


def test_feasibility_margins_reject_poses_at_the_edge_of_reach_and_limits(robot_env):
    from polarnet_ms.planning.feasibility import waypoints_reachable
    from polarnet_ms.sim.poses import yaw_pose
    from polarnet_ms.sim.waypoints import Waypoint

    kin = PandaKinematics(robot_env.unwrapped.agent.robot)
    base = np.asarray(kin.base_pose.p)
    reachable = lambda wps, **margins: waypoints_reachable(kin, REST_QPOS, wps, np.random.default_rng(0), **margins)  # noqa: E731
    # Top-down poses further and further in front of the base, 15 cm above it: the last reachable one.
    top_down = lambda x: Waypoint(sapien.Pose(base + [x, 0.0, 0.15], TOP_DOWN.q))  # noqa: E731
    edge = max(x for x in np.arange(0.5, 1.0, 0.01) if reachable([top_down(x)]))
    assert reachable([top_down(edge)]) and not reachable([top_down(edge)], reach_margin=0.03)
    assert reachable([top_down(edge - 0.05)], reach_margin=0.03)
    # A straight-line twist that takes joint 7 to within 0.1 rad of its limit.
    start = REST_QPOS.copy()
    start[6] = kin.upper[6] - 0.3
    here = kin.tcp_pose(start)
    twisted = yaw_pose([0, 0, 0], -0.2) * sapien.Pose(q=here.q)   # about world z: joint 7 turns +0.2 rad
    path = [Waypoint(here), Waypoint(sapien.Pose(here.p, twisted.q), linear=True)]
    assert reachable(path) and not reachable(path, joint_margin=0.15)


@pytest.fixture()
def box_below_the_hand():
    """An own push_buttons env with a wide static box 1.5 cm below the fingertips of a top-down hand
    (configuration ``near``); the robot is at ``far``, 15 cm higher. Returns (base, kin, near, far)."""
    import task_defs

    base = task_defs.task_class("push_buttons")(obs_mode="state", sim_backend="physx_cpu")
    base.reset(seed=0)
    kin = PandaKinematics(base.agent.robot)
    rng = np.random.default_rng(3)
    near = kin.solve(sapien.Pose(p=[0.3, -0.3, 0.95], q=TOP_DOWN.q), REST_QPOS, rng)
    far = kin.solve(sapien.Pose(p=[0.3, -0.3, 1.10], q=TOP_DOWN.q), near, rng)
    probe = CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.0)
    probe._place_robot(near)
    lowest = min(obj.getAABB().min_[2] for name, obj, _ in probe._moving if "finger" in name)  # the fingertips
    builder = base.scene.create_actor_builder()
    builder.add_box_collision(half_size=[0.15, 0.15, 0.02])
    builder.initial_pose = sapien.Pose(p=[0.3, -0.3, lowest - 0.015 - 0.02])
    builder.build_static(name="test_slab")
    base.agent.robot.set_qpos(far)
    try:
        yield base, kin, near, far
    finally:
        base.close()


def test_the_broad_phase_applies_the_margin(box_below_the_hand):
    """Fingertips 1.5 cm above a box, margin 2.5 cm (place_cups'): their bounding boxes do not overlap, so
    coal's manager alone never hands the pair to the narrow phase; the evaluator's world reports it."""
    from polarnet_ms.planning.executor import ArmExecutor

    base, kin, near, _ = box_below_the_hand
    plain = CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.025)
    assert not plain.in_collision(near)                  # what the manager alone misses: the 1.5 cm gap
    assert CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.025, inflate=True).in_collision(near)
    assert not CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.01, inflate=True).in_collision(near)
    executor = ArmExecutor(base, np.random.default_rng(0), margin=0.025, exact_margin=True)
    assert executor.world().in_collision(near) and not executor.world().in_collision(executor.qpos())


def test_a_start_inside_the_margin_keeps_its_clearance(box_below_the_hand):
    """The move starts 1.5 cm above the box, inside the 2.5 cm margin, not touching. Counted as in
    collision (the old rule), no checked plan could leave the start; the box keeps its 1.5 cm instead:
    the hand can rise along the straight line, but not go down 1 cm."""
    from polarnet_ms.planning.executor import CLEARANCE_SLACK, ArmExecutor, PlanningError

    base, kin, near, _ = box_below_the_hand
    base.agent.robot.set_qpos(near)
    executor = ArmExecutor(base, np.random.default_rng(0), margin=0.025, exact_margin=True)
    start = executor.qpos()
    world = CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.025, inflate=True)
    touched, clearance = world.start_contacts(start)
    assert not touched and [c.entity.name for c in clearance] == ["scene-0_test_slab"]
    assert 0.013 < next(iter(clearance.values())) < 0.017
    old_rule = CollisionWorld(base.agent.robot, kin, _srdf(base), margin=0.025, inflate=True, ignored=touched)
    assert old_rule.in_collision(start)                                  # the case: the start is "blocked"
    assert not executor.world().in_collision(start)
    assert executor.start_checks == {"in_margin": 1, "blocked": 0}
    here = kin.tcp_pose(start)
    path, planner = executor.plan(sapien.Pose(here.p + [0, 0, 0.1], here.q), linear_first=True)
    assert planner == "linear" and len(path) > 5
    with pytest.raises(PlanningError):                                   # 0.5 cm left < 1.5 cm - slack
        executor.plan(sapien.Pose(here.p - [0, 0, 0.01], here.q), linear_first=True)
    assert CLEARANCE_SLACK < 0.01
    assert executor.start_checks == {"in_margin": 3, "blocked": 0}


def test_a_toppra_failure_is_a_timing_error(monkeypatch):
    import toppra.algorithm

    from polarnet_ms.planning.timing import TimingError

    path = np.array([REST_QPOS[:7], REST_QPOS[:7] + 0.3])
    monkeypatch.setattr(toppra.algorithm.TOPPRA, "compute_trajectory", lambda self, *a, **k: None)
    with pytest.raises(TimingError, match="no feasible"):
        time_parameterize(path, 0.05)

    def broken(self, *a, **k):
        raise ValueError("bad path")

    monkeypatch.setattr(toppra.algorithm.TOPPRA, "compute_trajectory", broken)
    with pytest.raises(TimingError, match="ValueError: bad path"):
        time_parameterize(path, 0.05)
    assert issubclass(TimingError, RuntimeError)       # demo_gen sees what it saw before


def test_an_opening_is_followed_by_half_a_second_for_objects_to_drop(robot_env):
    """RLBench's Discrete gripper steps the scene 10 more times (50 ms each) after opening."""
    from polarnet_ms.planning.executor import ArmExecutor

    executor = ArmExecutor(robot_env, np.random.default_rng(0))
    executor.actuate_gripper(0.0)
    fingers = []
    real_step = executor.step

    def recording(arm_q):
        real_step(arm_q)
        fingers.append(executor.qpos()[ARM_DOF:].copy())

    executor.step = recording
    steps = executor.actuate_gripper(1.0)
    assert steps == len(fingers) and executor.release_steps * executor.dt == pytest.approx(0.5)
    moving = [i for i in range(1, len(fingers)) if np.max(np.abs(fingers[i] - fingers[i - 1])) >= 2e-4]
    assert moving and steps - (moving[-1] + 1) >= executor.release_steps   # >= 0.5 s after the fingers stopped
    np.testing.assert_allclose(fingers[-1], 0.04, atol=2e-3)
