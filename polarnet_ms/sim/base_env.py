"""The scene every task shares: RLBench's tabletop with a Panda and four 128x128 cameras.

World frame = RLBench's: z up, table top at z = 0.752, the Panda base at (-0.268, 0, 0.752)
facing +x; each task's root is placed on the table at a random position and yaw inside the
workspace box, as RLBench's ``_place_task`` does.

Episode: ``reset(seed=s, options={"variation": v})``. All randomness comes from
``numpy.random.default_rng(s)``; with no variation given, it is drawn from that generator
(PerAct's "all variations"). A task declares its variations as data (``variations``, a
:class:`~polarnet_ms.sim.variations.Variations`): the index decodes to named values
(``self.values``) that its hooks read. Physics steps with no rendering; :meth:`capture` renders
the cameras (at keysteps only).
"""

from __future__ import annotations

from typing import Iterator

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.types import SimConfig

from polarnet_ms.data.episode import CAMERAS, TABLE_TOP_Z, CameraFrame, Keystep
from polarnet_ms.planning.feasibility import waypoints_reachable
from polarnet_ms.planning.kinematics import PandaKinematics
from polarnet_ms.random_streams import Stream, scene_rng, stream_rng

from . import lowpoly_panda  # noqa: F401  (registers the "panda_lowpoly" agent)
from .builders import build_box
from .conditions import Condition
from .poses import about_y, wxyz, xyzw, yaw_pose
from .render import render_backend_name
from .variations import Values, VariationError, Variations
from .waypoints import Waypoint

# RLBench's Panda model frame is link0's bounding-box centre at (-0.309, 0, 0.82); link0's URDF
# origin sits 4.1 cm in front of and 7 cm below that centre.
ROBOT_BASE = (-0.268, 0.0, TABLE_TOP_Z)
# RLBench's Panda start (panda.ttm), fingers fully open.
REST_QPOS = np.array([0.0, 0.1745, 0.0, -0.8727, 0.0, 1.2217, 0.7854, 0.04, 0.04])
# Box (world x, y) that a task's rotated footprint must stay inside (RLBench's `workspace`).
WORKSPACE_X = (-0.075, 0.575)
WORKSPACE_Y = (-0.455, 0.455)
TABLE_X, TABLE_Y = (-0.7, 1.0), (-0.9, 0.9)
CAMERA_SIZE = 128
# RLBench's static cameras as recorded RLBench observations carry them (obs.misc extrinsics and
# intrinsics; docs/DATASET.md gives the sources): name -> (eye, point on the table top the optical axis
# meets, far plane), world metres. No roll: image-up is world-up projected off the optical axis.
STATIC_CAMERAS = {
    "left_shoulder": ((-0.175, 0.20, 1.98), (0.389, 0.101, TABLE_TOP_Z), 3.2),
    "right_shoulder": ((-0.175, -0.20, 1.98), (0.389, -0.101, TABLE_TOP_Z), 3.2),
    "front": ((1.35, 0.0, 1.58), (-0.426, 0.0, TABLE_TOP_Z), 4.5),
}
STATIC_FOV_DEG = 40.0       # RLBench: |f| = 175.84 px at 128 px
WRIST_FOV_DEG = 60.0        # RLBench: |f| = 110.85 px at 128 px
WRIST_FAR = 3.5
WRIST_TILT_DEG = 5.0        # RLBench's wrist camera is pitched ~5 deg toward the gripper axis
# On panda_hand: camera +x along the hand's approach axis (+z), 5 cm off-axis (RLBench: ~9 cm
# behind the tip, 5 cm off-axis), pitched down (toward the fingers) by WRIST_TILT_DEG.
WRIST_MOUNT = sapien.Pose(p=[0.0465, -0.02, 0.036], q=[0.0, 0.70710678, 0.0, 0.70710678]) * about_y(
    np.deg2rad(WRIST_TILT_DEG))
SETTLE_STEPS = 10           # RLBench STEPS_BEFORE_EPISODE_START, in control steps of 0.05 s
PLACEMENT_TRIES = 40        # RLBench retries init_episode up to 40 times on reset
YAW_DRAWS = 100             # RLBench's SpawnBoundary.MAX_SAMPLES: draws for one placement


# What fixes the scenes and the expert's targets for a seed, recorded in every dataset's settings: the
# SpawnBoundary placement (2026-12-16) and waypoints rigid in their objects' frames (2026-12-17).
# Change it whenever the same seed would give another scene or other expert targets.
SCENE_RULES = "spawn-boundary/object-frame-waypoints"

MAX_EPISODE_STEPS = 10_000  # control steps; evaluation caps episodes by keysteps, not steps


# Every registered task's class by its RLBench name (``task_defs`` imports the suite's modules, which fill it).
TASK_CLASSES: dict[str, type[RLBenchEnv]] = {}


def register_task(task_name: str, version: int = 1):
    """Class decorator: the task ``task_name`` (RLBench's name, e.g. ``open_drawer``), registered with
    ManiSkill/gymnasium as its CamelCase env id (``OpenDrawer-v1``) and kept in :data:`TASK_CLASSES`."""
    def wrap(cls):
        cls.task_name = task_name
        cls.env_id = "".join(word.capitalize() for word in task_name.split("_")) + f"-v{version}"
        TASK_CLASSES[task_name] = cls
        return register_env(cls.env_id, max_episode_steps=MAX_EPISODE_STEPS)(cls)
    return wrap


class RLBenchEnv(BaseEnv):
    """Base of every task. Subclasses set the class attributes and implement the hooks below."""

    SUPPORTED_ROBOTS = ["panda_lowpoly", "panda"]
    SUPPORTED_REWARD_MODES = ["sparse", "none"]
    task_name: str = ""  # both set by @register_task
    env_id: str = ""
    # The variations, in RLBench's index order: each index's named values and instruction templates.
    variations: Variations | None = None
    variation_count: int = 1  # len(variations), set for every subclass that has them
    base_rotation_bounds: tuple[float, float] = (-np.pi, np.pi)
    # The task's footprint in its own frame, ((xmin, xmax), (ymin, ymax)) metres, used for placement.
    task_bounds: tuple[tuple[float, float], tuple[float, float]] = ((-0.1, 0.1), (-0.1, 0.1))
    # Margins of the reset's reachability check (rad from joint limits, m of extra reach), for tasks
    # whose waypoints are predicted at reset (see polarnet_ms.planning.feasibility).
    feasibility_joint_margin: float = 0.0
    feasibility_reach_margin: float = 0.0
    # Clearance (m) the planner keeps from obstacles; more where the arm's tracking lag meets clutter.
    planning_margin: float = 0.01
    # PolarNet's point clouds keep the table's points for the tasks whose objects slide or lie flat on it
    # (its preprocessing's list: slide_block_to_color_target, reach_and_drag, stack_blocks); recorded in
    # each dataset (trajectory.json) and checkpoint.
    keeps_table_points: bool = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.variations is not None:
            cls.variation_count = len(cls.variations)

    @classmethod
    def instructions(cls, variation: int) -> list[str]:
        """Every description template of the variation filled with its values, verbatim (RLBench order)."""
        if cls.variations is None:
            raise NotImplementedError(f"{cls.__name__} declares no variations")
        return cls.variations.instructions(variation)

    # ----- hooks for tasks -------------------------------------------------------------------
    def load_task(self) -> None:
        """Build the task's objects (called once per scene build)."""

    def init_episode(self, values: Values, rng: np.random.Generator) -> Condition:
        """Place objects relative to ``self.task_pose``, set colours for the variation's named ``values``
        (also ``self.values``); return the success condition."""
        raise NotImplementedError

    def expert(self) -> Iterator[Waypoint]:
        """The scripted demonstration's waypoints, computed from the current state."""
        raise NotImplementedError

    def graspable(self) -> list:
        """Actors the gripper may hold (for NothingGrasped and the collision world)."""
        return []

    # ----- ManiSkill plumbing ------------------------------------------------------------------
    def __init__(self, *args, robot_uids="panda_lowpoly", render_backend=None, control_mode="pd_joint_pos",
                 reconfiguration_freq=1, **kwargs):
        """``reconfiguration_freq=1`` rebuilds the physics scene at every reset (~0.2 s): PhysX keeps
        contact and sleep state across resets, so without it an episode depends (at 1e-5 m) on the
        episodes run before it in the same process."""
        if int(kwargs.get("num_envs", 1)) != 1:
            raise ValueError(f"{type(self).__name__} runs one scene per process (num_envs=1; got "
                             f"{kwargs['num_envs']}): run several processes instead (demo_gen/eval --workers, Ray)")
        self.variation = 0
        self.values = self.variations.values(0) if self.variations is not None else Values()
        self.task_pose = sapien.Pose()
        self.success_condition: Condition | None = None
        super().__init__(*args, robot_uids=robot_uids, control_mode=control_mode,
                         render_backend=render_backend or render_backend_name(),
                         reconfiguration_freq=reconfiguration_freq, **kwargs)

    def reset(self, seed=None, options=None):
        if seed is not None and np.ndim(seed) == 0:
            gym.Env.reset(self, seed=int(seed))  # gymnasium's own np_random, seeded as its API promises
        return super().reset(seed=seed, options=options)

    @property
    def _default_sim_config(self):
        return SimConfig(sim_freq=100, control_freq=20)

    @property
    def _default_sensor_configs(self):
        configs = [CameraConfig(name, sapien_utils.look_at(eye, target), CAMERA_SIZE, CAMERA_SIZE,
                                fov=np.deg2rad(STATIC_FOV_DEG), near=0.01, far=far)
                   for name, (eye, target, far) in STATIC_CAMERAS.items()]
        configs.append(CameraConfig("wrist", WRIST_MOUNT, CAMERA_SIZE, CAMERA_SIZE, fov=np.deg2rad(WRIST_FOV_DEG),
                                    near=0.01, far=WRIST_FAR, mount=self.agent.robot.links_map["panda_hand"]))
        return configs

    @property
    def _default_human_render_camera_configs(self):
        return CameraConfig("render_camera", sapien_utils.look_at((1.0, 0.9, 1.6), (0.2, 0.0, 0.8)),
                            512, 512, fov=np.deg2rad(55), near=0.01, far=10.0)

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=ROBOT_BASE))

    def _load_scene(self, options: dict):
        size = [TABLE_X[1] - TABLE_X[0], TABLE_Y[1] - TABLE_Y[0], TABLE_TOP_Z]
        centre = [(TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_Y[0] + TABLE_Y[1]) / 2, TABLE_TOP_Z / 2]
        self.table = build_box(self.scene, "table", size, (0.55, 0.42, 0.32), body="static", density=1000.0,
                               at=centre)
        self.ground = self._build_floor()
        self.load_task()

    def _build_floor(self):
        """A collision plane and a plain 12-triangle visual slab (ManiSkill's textured 100 m grid
        has 20 k triangles: more than the robot, and rebuilt at every reset)."""
        builder = self.scene.create_actor_builder()
        builder.add_plane_collision(sapien.Pose(q=[0.7071068, 0, -0.7071068, 0]))  # normal +z
        builder.add_box_visual(sapien.Pose(p=[0, 0, -0.01]), [10.0, 10.0, 0.01],
                               material=sapien.render.RenderMaterial(base_color=[0.45, 0.47, 0.50, 1.0]))
        builder.initial_pose = sapien.Pose()
        return builder.build_static(name="floor")

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        seed = int(self._episode_seed[0])
        rng = scene_rng(seed)
        variation = options.get("variation")
        # Own stream for the variation draw: the scene is the same whether or not it was given.
        drawn = int(stream_rng(seed, Stream.VARIATION).integers(self.variation_count))
        self.variation = drawn if variation is None else int(variation)
        if not 0 <= self.variation < self.variation_count:
            raise VariationError(f"{self.task_name}: variation {variation} out of range "
                                 f"0..{self.variation_count - 1}")
        self.values = self.variations.values(self.variation)
        self.agent.reset(REST_QPOS)
        self.agent.robot.set_joint_drive_targets(torch.tensor(REST_QPOS, dtype=torch.float32)[None],
                                                 self.agent.robot.active_joints)
        check_rng = stream_rng(seed, Stream.RESET_CHECK)  # IK restarts must not shift the episode's draws
        # RLBench retries a placement its demo cannot reach and raises after PLACEMENT_TRIES; here the
        # last placement is kept and flagged, so callers record it (reason "reset_infeasible").
        self.reset_feasible = False
        for self.placement_attempts in range(1, PLACEMENT_TRIES + 1):
            self.task_pose, fits = self._sample_task_pose(rng)
            self.success_condition = self.init_episode(self.values, rng)
            if fits and waypoints_reachable(self._kinematics(), REST_QPOS, self.expert(), check_rng,
                                   self.feasibility_joint_margin, self.feasibility_reach_margin):
                self.reset_feasible = True
                break
        self._settle()
        if self.success_condition is not None:
            self.success_condition.start()  # baselines after settling: a sagging spring is not a press

    def _kinematics(self) -> PandaKinematics:
        if getattr(self, "_kin", None) is None or self._kin.robot is not self.agent.robot:
            self._kin = PandaKinematics(self.agent.robot)
        return self._kin

    def _settle(self):
        for _ in range(SETTLE_STEPS * self._sim_steps_per_control):
            self.scene.step()

    def _sample_task_pose(self, rng: np.random.Generator) -> tuple[sapien.Pose, bool]:
        """RLBench's SpawnBoundary for the whole task -> (pose, whether the footprint fits).

        The yaw is uniform in ``base_rotation_bounds``, re-drawn (up to YAW_DRAWS times) while the task's
        footprint ``task_bounds`` rotated by it is wider or deeper than the workspace; then (x, y) is
        uniform over the positions that keep the rotated footprint inside. When no draw fits, the last
        one is kept, pushed against the workspace's low edges, and the placement counts as failed.
        """
        (x0, x1), (y0, y1) = self.task_bounds
        corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
        room = np.array([WORKSPACE_X[1] - WORKSPACE_X[0], WORKSPACE_Y[1] - WORKSPACE_Y[0]])
        for _ in range(YAW_DRAWS):
            yaw = rng.uniform(*self.base_rotation_bounds)
            c, s = np.cos(yaw), np.sin(yaw)
            rotated = corners @ np.array([[c, s], [-s, c]])
            lo, hi = rotated.min(axis=0), rotated.max(axis=0)
            fits = bool(np.all(hi - lo <= room))
            if fits:
                break
        x = rng.uniform(WORKSPACE_X[0] - lo[0], max(WORKSPACE_X[0] - lo[0], WORKSPACE_X[1] - hi[0]))
        y = rng.uniform(WORKSPACE_Y[0] - lo[1], max(WORKSPACE_Y[0] - lo[1], WORKSPACE_Y[1] - hi[1]))
        return yaw_pose([x, y, TABLE_TOP_Z], yaw), fits

    def evaluate(self) -> dict:
        ok = bool(self.success_condition()) if self.success_condition is not None else False
        return dict(success=torch.tensor([ok]))

    def _get_obs_extra(self, info: dict) -> dict:
        return dict(tcp_pose=self.agent.tcp.pose.raw_pose)  # (1, 7) [x, y, z, qw, qx, qy, qz] (SAPIEN order)

    def compute_sparse_reward(self, obs, action, info):
        return info["success"].float()

    def perturb_static_cameras(self, rng: np.random.Generator, factor: float) -> None:
        """PolarNet's robustness test: shift each static camera by up to +-``factor`` cm per axis and
        turn it by up to +-5*``factor`` degrees about each of its axes (the wrist camera is untouched).
        Poses come fresh from the config at every reset, so perturbations never accumulate."""
        from scipy.spatial.transform import Rotation

        for name in STATIC_CAMERAS:
            camera = self.scene.sensors[name].camera
            pose = camera.get_local_pose().sp
            shift = rng.uniform(-factor, factor, 3) * 0.01
            turn = Rotation.from_euler("xyz", rng.uniform(-5 * factor, 5 * factor, 3), degrees=True).as_quat()
            camera.set_local_pose(sapien.Pose(p=pose.p + shift, q=pose.q) * sapien.Pose(q=wxyz(turn)))

    # ----- observations --------------------------------------------------------------------
    def entity_pose(self, name: str) -> np.ndarray:
        """(7,) world pose [x, y, z, qx, qy, qz, qw] of the actor or articulation (root) ``name``."""
        entity = self.scene.actors.get(name) or self.scene.articulations.get(name)
        if entity is None:
            raise KeyError(f"{self.task_name}: no actor or articulation named {name!r}")
        pose = entity.pose.sp
        return np.array([*pose.p, *xyzw(pose.q)], dtype=np.float64)

    def tcp_pose(self) -> np.ndarray:
        """(7,) world TCP pose [x, y, z, qx, qy, qz, qw] (xyzw, the dataset's order)."""
        pose = self.agent.tcp.pose.sp
        return np.array([*pose.p, *xyzw(pose.q)], dtype=np.float64)

    def capture(self, gripper_open: float, frame: int = 0, cameras=CAMERAS) -> Keystep:
        """Render ``cameras`` now and return a :class:`Keystep` (RGB, depth m, intrinsics, extrinsics)."""
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensors = {name: self.scene.sensors[name] for name in cameras}
        for sensor in sensors.values():
            sensor.capture()
        frames = {}
        for name, sensor in sensors.items():
            raw = sensor.get_obs(rgb=True, depth=True, position=False, segmentation=False)
            params = sensor.get_params()
            depth_mm = raw["depth"][0, ..., 0].cpu().numpy().astype(np.float32)
            frames[name] = CameraFrame(
                rgb=raw["rgb"][0].cpu().numpy().astype(np.uint8),
                depth=depth_mm / 1000.0,
                intrinsic=params["intrinsic_cv"][0].cpu().numpy().astype(np.float64),
                cam2world=np.linalg.inv(_homogeneous(params["extrinsic_cv"][0].cpu().numpy())),
            )
        return Keystep(cameras=frames, tcp_pose=self.tcp_pose(), gripper_open=float(gripper_open),
                       qpos=self.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64), frame=frame)


def _homogeneous(extrinsic: np.ndarray) -> np.ndarray:
    """(3, 4) world->camera [R|t] to (4, 4)."""
    out = np.eye(4)
    out[:3, :4] = extrinsic
    return out
