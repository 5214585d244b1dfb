"""sweep_to_dustpan_of_size — pick up a broom and sweep five pieces of dirt into the tall or the short dustpan.

Variations (2, RLBench order): 0 tall, 1 short (the dustpan the dirt must end up in).
Randomisation: none inside the task; whole-task yaw +-pi, re-drawn while the task's rotated bounding
box does not fit the workspace (as for every task): this one fits only within ~12 deg of yaw 0 or pi.
Scene (RLBench's model, re-drawn at its sizes): five dynamic 1 cm dirt cubes (2 g, (0.46, 0.31,
0.31)) dropped from 2.5 cm onto the table at (0.05, -0.05), (0.025, 0), (0, -0.05), (0.05, 0),
(0, -0.075); a dynamic 5 kg 0.1 x 0.1 x 0.5 m broom holder at (-0.175, 0.376) with a 0.65 m broom
(a 2.2 cm square handle, a 0.26 m wide head) leaning 24 deg on its top edge, head flat on the
table; two static dustpans, each a 1 mm floor with a 3 cm ramped lip facing the dirt, a back
wall, side walls over the back 45 % of their depth and a handle: the tall one 0.27 x 0.22 m,
walls 9 cm, a 0.60 m pole, centred at (0, -0.30), opening +y; the short one 0.16 x 0.13 m, walls
5 cm, a 0.36 m handle rising 65 deg behind it, centred at (0.044, 0.203), opening -y.
Success: all five dirt cubes inside the chosen dustpan's sensor box at once: tall 0.25 x 0.15 m
at (0, -0.275), 5 cm high; short 0.15 x 0.09 m at (0.041, 0.187), 3 cm high.
Expert (5 waypoints, as RLBench's): 8.3 cm in front of the handle (-y), 32.5 cm up; at the
handle, close; then, ignoring collisions, RLBench's sweep path for the dustpan, the hand tilted
20 deg down its approach (+y) with the fingers along x throughout: tall, the start (-0.02,
0.235), the same pose again, a sweep along -y to (-0.02, -0.115); short, 6 cm above the start
(-0.007, -0.041), down to it, a sweep along +y to (-0.007, 0.30). The head trails the hand by
13 cm, so each sweep ends with the head's face at the sensor's centre, 7 cm (tall) or 5 cm
(short) inside the lip.

Port choices: the lean (24 deg) is what RLBench's holder and grasp point (-0.17, 0.235, 0.325)
imply; the head is set level at that lean. RLBench's hand heights are TCP targets here only for
the grasp: the last three poses put the head's lowest edge 3 mm above the table (6 cm more for
the short path's first), computed from the broom's pose in the hand just before each move, as it
may pivot a little between the pads (RLBench attaches it rigidly); the handle's friction is 1.0.
The tall sweep starts at the grasp's y (RLBench: 2.5 cm further +y, which pushes the handle into
the holder). The last two moves are straight Cartesian lines (RLBench plans them in joint space).
Our executor sweeps at up to ~0.75 m/s: the dirt's friction (1.0) and the pans' floors (1.0) keep
it from sliding past the sensor, and the head pushes it from 3 mm up so it slides, not tumbles.
Side walls cover only the back of each dustpan: the 0.26 m head is wider than both.

Frames: the grasp and the pre-grasp are fixed in the broom's frame (anchor ``broom``): of the two
hands pi apart about the approach (equivalent for the square handle), always the one whose tool x
axis points down the handle (:func:`hand_rotation`). Over the whole task it keeps the wrist joint
at 1.6-1.8 rad in the placements with yaw near 0 and within 0.3 rad of 0 in those near pi (the two
the footprint admits); its limit is 2.9. The other hand, which an earlier rule took for yaws near 0
(chosen by the robot's line of sight), puts it near -1.5 rad there and near its limit near pi. The
sweep poses are fixed in the chosen dustpan's frame (anchor ``dustpan_tall`` / ``dustpan_short``),
given the broom's pose in the hand. No scene is re-drawn for this rule: the reset's reachability
check (as for every task) re-draws only placements whose waypoints are out of reach.
"""

from dataclasses import dataclass

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import add_box, build_box
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, sensor_box
from polarnet_ms.sim.hand import pose_in_hand
from polarnet_ms.sim.poses import about_x, pose_from_matrix, task_local
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

DIRT_EDGE, DIRT_MASS, DIRT_RGB, DIRT_DROP_Z = 0.01, 0.002, (0.46, 0.31, 0.31), 0.025
DIRT_FRICTION = 1.0
DIRT_XY = [(0.05, -0.05), (0.025, 0.0), (0.0, -0.05), (0.05, 0.0), (0.0, -0.075)]
HOLDER_SIZE, HOLDER_MASS, HOLDER_XY, HOLDER_RGB = (0.1, 0.1, 0.5), 5.0, (-0.175, 0.376), (0.30, 0.30, 0.34)
# Broom frame: origin at the head's bottom centre, x along the head, the handle leaning towards +y.
LEAN = np.deg2rad(24.0)
HEAD_SIZE, HEAD_MASS = (0.26, 0.035, 0.03), 0.07
HANDLE_LENGTH, HANDLE_WIDTH, HANDLE_MASS, HANDLE_FRICTION = 0.62, 0.022, 0.12, 1.0
WOOD, BRISTLES = (0.62, 0.45, 0.28), (0.85, 0.70, 0.35)
HANDLE_AXIS = np.array([0.0, np.sin(LEAN), np.cos(LEAN)])
GRASP_Z, HAND_TILT, PRE_GRASP_BACK = 0.325, np.deg2rad(20.0), 0.083
HEAD_BEHIND = (GRASP_Z - HEAD_SIZE[2]) * np.tan(LEAN)  # the head's centre trails the grasp point along -y
# At rest the handle lies on the holder's top edge nearest the dirt, the head flat on the table.
BROOM_AT_REST = (HOLDER_XY[0], HOLDER_XY[1] - HOLDER_SIZE[1] / 2 - HANDLE_WIDTH / 2 / np.cos(LEAN)
                 - (HOLDER_SIZE[2] - HEAD_SIZE[2]) * np.tan(LEAN), 0.0)
GRASP_XY = (BROOM_AT_REST[0], BROOM_AT_REST[1] + HEAD_BEHIND)  # task frame, where the hand takes the handle
HEAD_CLEARANCE = 0.003                                 # the head's lowest edge above the table while sweeping
# Per variation: RLBench's hand path (task x, y) and the head's extra height at each point.
SWEEPS = [[(-0.02, 0.235, 0.0), (-0.02, 0.235, 0.0), (-0.02, -0.115, 0.0)],
          [(-0.007, -0.041, 0.06), (-0.007, -0.041, 0.0), (-0.007, 0.30, 0.0)]]
SWEEP_NAMES = [("sweep_start", "sweep_start_again", "sweep"), ("above_sweep_start", "sweep_start", "sweep")]


@dataclass(frozen=True)
class Dustpan:
    """Its frame: footprint centre on the table, the lip at +y (opening towards the dirt)."""
    name: str
    centre: tuple[float, float]
    yaw: float                      # task frame
    size: tuple[float, float]       # width (x), depth (y)
    wall_height: float
    handle_length: float
    handle_elevation: float         # rad above the horizontal, rising from the back wall's top
    sensor_xy: tuple[float, float]  # task frame
    sensor_size: tuple[float, float]
    sensor_height: float


DUSTPANS = [Dustpan("tall", (0.0, -0.30), 0.0, (0.27, 0.22), 0.09, 0.51, np.pi / 2,
                    (0.0, -0.275), (0.25, 0.15), 0.05),
            Dustpan("short", (0.044, 0.203), np.pi, (0.16, 0.13), 0.05, 0.36, np.deg2rad(65.0),
                    (0.041, 0.187), (0.15, 0.09), 0.03)]
PAN_RGB = [(0.15, 0.35, 0.75), (0.80, 0.25, 0.20)]
PAN_FRICTION = 1.0  # floor and lip: swept dirt stops in the pan
FLOOR, WALL, LIP, SIDE_DEPTH = 0.001, 0.006, 0.03, 0.45  # floor/wall thickness, ramp length, side walls' share


def hand_rotation() -> np.ndarray:
    """(3, 3) TCP rotation in the task frame (the broom's at rest, but for its offset): the approach
    along +y tilted HAND_TILT down, the fingers closing along x, the tool x axis down the handle.
    Measured with our IK: the wrist joint is ~+1.6-1.8 rad for yaws near 0 and within ~0.3 rad of 0
    for yaws near pi, the two placements the footprint admits."""
    t = HAND_TILT
    up_handle = np.column_stack([[0.0, np.sin(t), np.cos(t)], [1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)]])
    return up_handle @ np.diag([-1.0, -1.0, 1.0])


def build_broom(scene):
    builder = scene.create_actor_builder()
    head_density = HEAD_MASS / float(np.prod(HEAD_SIZE))
    handle_density = HANDLE_MASS / (HANDLE_LENGTH * HANDLE_WIDTH ** 2)
    w, d, h = HEAD_SIZE
    add_box(builder, (0, 0, h / 2), HEAD_SIZE, density=head_density)
    add_box(builder, (0, 0, 0.3 * h), (w, d, 0.6 * h), BRISTLES, collision=False)
    add_box(builder, (0, 0, 0.8 * h), (w, d, 0.4 * h), WOOD, collision=False)
    centre = np.array([0.0, 0.0, h]) + HANDLE_AXIS * HANDLE_LENGTH / 2
    add_box(builder, about_x(-LEAN, centre), (HANDLE_WIDTH, HANDLE_WIDTH, HANDLE_LENGTH), WOOD,
            density=handle_density, friction=HANDLE_FRICTION)
    builder.initial_pose = sapien.Pose()
    return builder.build(name="broom")


def build_dustpan(scene, pan: Dustpan, rgb):
    builder = scene.create_actor_builder()
    (w, d), h = pan.size, pan.wall_height
    add_box(builder, (0, -LIP / 2, FLOOR / 2), (w, d - LIP, FLOOR), rgb, density=1000.0,
            friction=PAN_FRICTION)
    slope = np.arctan2(FLOOR, LIP)  # the ramp's top runs from the table at the front edge up to the floor
    top_mid = np.array([0.0, d / 2 - LIP / 2, FLOOR / 2])
    normal = np.array([0.0, np.sin(slope), np.cos(slope)])
    add_box(builder, about_x(-slope, top_mid - normal * WALL / 2), (w, np.hypot(LIP, FLOOR), WALL), rgb,
            density=1000.0, friction=PAN_FRICTION)
    add_box(builder, (0, -d / 2 + WALL / 2, h / 2), (w, WALL, h), rgb, density=1000.0)
    side = SIDE_DEPTH * d
    for x in (-w / 2 + WALL / 2, w / 2 - WALL / 2):
        add_box(builder, (x, -d / 2 + side / 2, h / 2), (WALL, side, h), rgb, density=1000.0)
    direction = np.array([0.0, -np.cos(pan.handle_elevation), np.sin(pan.handle_elevation)])
    start = np.array([0.0, -d / 2 + WALL / 2, h])
    add_box(builder, about_x(np.pi / 2 - pan.handle_elevation, start + direction * pan.handle_length / 2),
            (0.02, 0.02, pan.handle_length), rgb, density=1000.0)
    builder.initial_pose = sapien.Pose()
    return builder.build_static(name=f"dustpan_{pan.name}")

TEMPLATES = ("sweep dirt to the {size} dustpan", "sweep the dirt up into the {size} dustpan",
             "use the broom to brush the dirt into the {size} dustpan", "clean up the dirt with the {size} pan")


@register_task("sweep_to_dustpan_of_size")
class SweepToDustpanOfSize(RLBenchEnv):
    variations = Variations.product(TEMPLATES, size=[pan.name for pan in DUSTPANS])
    task_bounds = ((-0.305, 0.135), (-0.41, 0.426))  # the broom's head at rest, the dustpans, the holder

    def load_task(self):
        self.dirt = [build_box(self.scene, f"dirt{k}", (DIRT_EDGE,) * 3, DIRT_RGB, mass=DIRT_MASS,
                               friction=DIRT_FRICTION) for k in range(len(DIRT_XY))]
        self.holder = build_box(self.scene, "broom_holder", HOLDER_SIZE, HOLDER_RGB, mass=HOLDER_MASS)
        self.broom = build_broom(self.scene)
        self.dustpans = [build_dustpan(self.scene, pan, rgb) for pan, rgb in zip(DUSTPANS, PAN_RGB)]

    def init_episode(self, values, rng):
        self.pan = [pan.name for pan in DUSTPANS].index(values.size)  # into DUSTPANS, SWEEPS, self.dustpans
        for dirt, xy in zip(self.dirt, DIRT_XY):
            dirt.set_pose(task_local(self.task_pose, (*xy, DIRT_DROP_Z)))
        self.holder.set_pose(task_local(self.task_pose, (*HOLDER_XY, HOLDER_SIZE[2] / 2)))
        self.broom.set_pose(task_local(self.task_pose, BROOM_AT_REST))
        for actor, pan in zip(self.dustpans, DUSTPANS):
            actor.set_pose(task_local(self.task_pose, (*pan.centre, 0.0), pan.yaw))
        pan = DUSTPANS[self.pan]
        sensor = sensor_box(self.task_pose, pan.sensor_xy, pan.sensor_size, 0.0, pan.sensor_height)
        return ConditionSet([DetectedIn(dirt, sensor) for dirt in self.dirt])

    def graspable(self):
        return [self.broom]

    def _hand_rotation(self) -> np.ndarray:
        """World (3, 3) TCP rotation: :func:`hand_rotation` in the task frame."""
        return self.task_pose.to_transformation_matrix()[:3, :3] @ hand_rotation()

    def _hand_pose(self, p) -> sapien.Pose:
        return pose_from_matrix(self._hand_rotation(), p)

    def _hand_for_head(self, xyz, grasp: sapien.Pose) -> sapien.Pose:
        """TCP pose (hand rotation fixed) that puts the head's bottom centre at task (x, y) and its
        lowest edge at task height z, with the broom as it sits in the hand now (as the planned
        ``grasp`` would hold it while it is not held)."""
        in_hand = pose_in_hand(self.agent, self.broom, grasp).to_transformation_matrix()
        w, d = HEAD_SIZE[:2]
        corners = np.array([[sx * w / 2, sy * d / 2, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)] + [[0, 0, 0, 1]])
        offsets = (self._hand_rotation() @ (in_hand @ corners.T)[:3]).T   # head points minus the TCP, world
        target = (self.task_pose * sapien.Pose(p=np.asarray(xyz, dtype=np.float64))).p
        p = target - offsets[-1]
        p[2] = target[2] - offsets[:, 2].min()
        return self._hand_pose(p)

    def expert(self):
        broom = self.broom.pose.sp
        grasp = self._hand_pose((broom * sapien.Pose(p=[0.0, 0.0, HEAD_SIZE[2]]
                                                     + HANDLE_AXIS * (GRASP_Z - HEAD_SIZE[2]) / HANDLE_AXIS[2])).p)
        back = self.task_pose.to_transformation_matrix()[:3, 1] * PRE_GRASP_BACK
        broom_name, pan = self.broom.name, self.dustpans[self.pan].name
        yield Waypoint(sapien.Pose(p=grasp.p - back, q=grasp.q), name="before_handle", anchor=broom_name)
        yield Waypoint(grasp, gripper=0.0, name="grasp_handle", anchor=broom_name)
        for k, ((x, y, up), name) in enumerate(zip(SWEEPS[self.pan], SWEEP_NAMES[self.pan])):
            head = (x, y - HEAD_BEHIND, HEAD_CLEARANCE + up)
            yield Waypoint(self._hand_for_head(head, grasp), ignore_collisions=True, linear=k > 0, name=name,
                           anchor=pan)
