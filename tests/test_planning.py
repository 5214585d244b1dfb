"""Planning stack: IK limits, coal collisions, replanning around obstacles, toppra limits."""

import numpy as np
import pytest
import sapien

from polarnet_ms.planning.collision import CollisionWorld
from polarnet_ms.planning.kinematics import ARM_DOF, PandaKinematics
from polarnet_ms.planning.planners import cartesian_line, joint_line, rrt_connect, shortcut
from polarnet_ms.planning.timing import PANDA_ACCELERATION_LIMITS, PANDA_VELOCITY_LIMITS, time_parameterize
from polarnet_ms.sim.base_env import REST_QPOS
from polarnet_ms.sim.waypoints import TOP_DOWN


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
