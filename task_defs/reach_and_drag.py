"""reach_and_drag — pick up a stick and use it to drag a cube onto the coloured target square.

Variations (20, RLBench order): the target square's colour, ``COLORS[i]``; the three distractor
squares are ``COLORS[(i + 5) % 20]``, ``COLORS[(i + 6) % 20]``, ``COLORS[(i + 7) % 20]``.
Randomisation: none inside the task; whole-task yaw +-pi.
Scene: a dynamic 8 cm cube (0.512 kg, (0.85, 0.85, 1.0)) at task (0.106, -0.150), yaw -80 deg; a
dynamic 0.36 m x 12.8 mm square stick (59 g) leaning with one end on the table and its middle on
the cube's edge (centre (0.145, -0.021, 0.058), 16.8 deg tilt); four flat 0.13 m squares with no
collision: the target at (-0.137, -0.154) on the robot's side of the cube, distractors at
(0.088, 0.121), (0.088, -0.379), (0.253, -0.153).
Success: the cube's bottom overlaps the target's sensor (0.10 x 0.10 m, 1 cm high, centred on
the table surface).
Expert (6 waypoints, as RLBench's): above the stick's raised end, open; grasp it 2.7 cm from
that end, close; lift (ignore_collisions); hold the stick in the vertical plane along the task's
+y, 2 cm beyond the cube's far (+x) side and 8 cm up; lower it (linear) until its far end is 2 cm
above the table and 1 cm past the cube's +y side, so it slopes 20 deg across the whole face; drag
along -x (linear, ignore_collisions) until the stick is 5 cm past the target's centre.

Port choices: RLBench's hand rolls 32 deg at wp4; ours lowers the stick to a fixed 20 deg slope,
which spans the cube's whole face (a steeper stick touches only a corner and spins the cube).
RLBench attaches the stick rigidly; here the pads hold it by friction alone. The stick's island is
solved with 60 PhysX position iterations (the scene's 15 leave the pinch under-converged and the
stick, held 2.7 cm from one end, creeps round the pads until its far end meets the table: 5-15
deg); it then sags 1-5 deg (friction 1.0). Each of the last three poses is computed from the
stick's pose in the hand just before the move; the reset's reachability check, which runs before
the grasp, assumes the usual 2.5 deg sag and, to absorb the error of that prediction, keeps 0.15 rad
from the joint limits and 3 cm of reach in hand (the drag ends far from the robot when the task is
turned about; without the margins 2 of 25 evaluation episodes met a joint limit or the edge of reach).
Lowering and dragging are straight lines (``linear``):
a joint-space move swings the stick over the cube or presses it into the table. The drag ignores
collisions: our planner counts the held stick as part of the hand (RLBench's does not) and the
stick must touch the cube to drag it. Grasp heights put the stick between the finger pads (our
TCP), not at RLBench's tip.

Frames: the three stick poses are fixed in the stick's frame (anchor ``stick``): of the two
top-down grasps across it (pi apart), always the one with the TCP's x axis along the stick towards
its raised end (an earlier rule took the one nearer world +x, which differed between the placements
near yaw 0 and near pi). The next two are fixed in the cube's frame (``cube``) and the drag's end in
the target square's (``target0``), given the stick's pose in the hand. The footprint admits yaws
within ~12 deg of 0 and of pi (and ~1 deg of +-pi/2); near pi the grasp has the wrist joint within
0.8 rad of its centre, near 0 2.2-2.9 rad from it (its limit is 2.9). Placements it cannot reach
within the joint margin above are re-drawn by the reset's reachability check. Seeds 2000-2099: 99
of 100 demos with this hand, 91 with the other (towards the lower end: its failures are straight
moves with no continuous IK, the wrist near its limit near pi).
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.blocks import build_cube, build_gripped_bar, build_square
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import DetectedIn, sensor_box
from polarnet_ms.sim.hand import grasping, pose_in_hand
from polarnet_ms.sim.poses import about_y, pose_from_matrix, task_local
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

CUBE_EDGE, CUBE_MASS, CUBE_RGB = 0.08, 0.512, (0.85, 0.85, 1.0)
CUBE_XY, CUBE_YAW = (0.106, -0.150), np.deg2rad(-80.0)
STICK_LENGTH, STICK_WIDTH, STICK_MASS, STICK_RGB = 0.36, 0.0128, 0.059, (0.45, 0.30, 0.18)
STICK_FRICTION = 1.0
# PhysX position iterations for the stick's island (the scene's 15 let it creep in the grip)
STICK_SOLVER_ITERATIONS = 60
STICK_SAG = np.deg2rad(2.5)   # the far end's usual sag in the grip (1-5 deg) when the carried poses are computed
# The stick's centre and the task-frame direction of its lower end: it rests on the table and the cube's edge.
STICK_CENTRE = (0.145, -0.021, 0.058)
STICK_HEADING = np.arctan2(0.138, 0.050)                                        # towards the lower end
STICK_TILT = np.arcsin((STICK_CENTRE[2] - STICK_WIDTH / 2) / (STICK_LENGTH / 2))  # 16.8 deg below horizontal
GRASP_FROM_CENTRE = 0.1535    # along the stick towards its raised end (RLBench's grasp point)
SQUARE_EDGE = 0.13
SQUARES = [(-0.137, -0.154), (0.088, 0.121), (0.088, -0.379), (0.253, -0.153)]  # target0, distractor1..3
DISTRACTOR_OFFSETS = (5, 6, 7)
SENSOR_EDGE, SENSOR_HEIGHT = 0.10, 0.01
ABOVE_Z = 0.178               # TCP height above the stick and after the lift
DRAG_SLOPE = np.deg2rad(20.0)  # the stick's slope while dragging: it spans the cube's face 2-6 cm up
END_HEIGHT = 0.02              # the stick's far end (axis) above the table while dragging
END_BEYOND = 0.01              # ... and past the cube's +y side
FACE_CLEARANCE = 0.02          # stick to the cube's far side before the drag
RAISE = 0.08                   # the stick first comes down beside the cube from this much higher
DRAG_END_BEYOND_TARGET = 0.05  # the stick stops this far past the target centre (cube centre ~ target)


def hand_rotation_between(local, world) -> np.ndarray:
    """(3, 3) rotation taking the orthonormal pair ``local`` (a, b) onto ``world`` (a', b')."""
    frame = lambda a, b: np.column_stack([a, b, np.cross(a, b)])  # noqa: E731
    return frame(*world) @ frame(*local).T

TEMPLATES = ("use the stick to drag the cube onto the {colour} target",
             "pick up the stick and use it to push or pull the cube onto the {colour} target",
             "drag the block towards the {colour} square on the table top",
             "grasping the stick by one end, pick it up and use the its other end to move the block onto the "
             "{colour} target")


@register_task("reach_and_drag")
class ReachAndDrag(RLBenchEnv):
    variations = Variations.product(TEMPLATES, colour=COLORS)
    keeps_table_points = True
    task_bounds = ((-0.21, 0.32), (-0.45, 0.19))  # the four squares
    feasibility_joint_margin = 0.15  # rad: the carried poses are predicted before the grasp
    feasibility_reach_margin = 0.03  # m

    def load_task(self):
        self.cube = build_cube(self.scene, "cube", CUBE_EDGE, CUBE_RGB, CUBE_MASS)
        self.stick = build_gripped_bar(self.scene, "stick", (STICK_LENGTH, STICK_WIDTH, STICK_WIDTH), STICK_RGB,
                                       STICK_MASS, STICK_FRICTION, STICK_SOLVER_ITERATIONS)
        self.squares = [build_square(self.scene, name, (SQUARE_EDGE, SQUARE_EDGE), COLORS[0][1])
                        for name in ("target0", "distractor1", "distractor2", "distractor3")]

    def init_episode(self, values, rng):
        self.cube.set_pose(task_local(self.task_pose, (*CUBE_XY, CUBE_EDGE / 2), CUBE_YAW))
        # Stick local x runs along its length; yaw to the heading, then pitch the +x end down.
        tilt = about_y(STICK_TILT)
        self.stick.set_pose(task_local(self.task_pose, STICK_CENTRE, STICK_HEADING) * tilt)
        target = COLORS.index(values.colour)
        colours = [target] + [(target + k) % len(COLORS) for k in DISTRACTOR_OFFSETS]
        for square, xy, colour in zip(self.squares, SQUARES, colours):
            square.set_pose(task_local(self.task_pose, (*xy, 0.0)))
            set_color(square, COLORS[colour][1])
        return DetectedIn(self.cube, sensor_box(self.task_pose, SQUARES[0], (SENSOR_EDGE, SENSOR_EDGE),
                                                 -SENSOR_HEIGHT / 2, SENSOR_HEIGHT))

    def graspable(self):
        return [self.stick]

    def _stick_in_hand(self, grasp: sapien.Pose):
        """The stick's axis in the TCP frame: (point nearest the TCP (3,), unit direction to the far
        end (3,), distance from that point to the far end). Measured while the stick is held;
        otherwise (the reset's reachability check) as the planned ``grasp`` would hold it."""
        held = grasping(self.agent, self.stick)
        rel = pose_in_hand(self.agent, self.stick, grasp)
        along = rel.to_transformation_matrix()[:3, 0]
        along[1] = 0.0  # the pads hold it in the TCP's x-z plane
        along /= np.linalg.norm(along)
        reach = float(rel.p @ along)
        origin = rel.p - reach * along
        if not held:  # the far end sags STICK_SAG in the grip once lifted (towards the TCP's +z, down)
            droop = np.array([0.0, 0.0, 1.0]) - along[2] * along
            along = np.cos(STICK_SAG) * along + np.sin(STICK_SAG) * droop / np.linalg.norm(droop)
        return origin, along, reach + STICK_LENGTH / 2

    def expert(self):
        stick = self.stick.pose.sp
        along = stick.to_transformation_matrix()[:3, 0]            # towards the lower end
        point = stick.p - GRASP_FROM_CENTRE * along
        heading = along[:2] / np.linalg.norm(along[:2])
        # Gripper down, fingers across the stick, the TCP's x axis along it towards its raised end.
        hand_x = -np.array([*heading, 0.0])
        down = np.column_stack([hand_x, np.cross([0.0, 0.0, -1.0], hand_x), [0.0, 0.0, -1.0]])
        grasp = pose_from_matrix(down, point)
        above = pose_from_matrix(down, [*point[:2], self.task_pose.p[2] + ABOVE_Z])
        stick_name, cube, target = self.stick.name, self.cube.name, self.squares[0].name
        yield Waypoint(above, gripper=1.0, name="above_stick", anchor=stick_name)
        yield Waypoint(grasp, gripper=0.0, name="grasp", anchor=stick_name)
        yield Waypoint(above, ignore_collisions=True, name="lift", anchor=stick_name)

        # Each pose is computed from the stick's pose in the hand just before the move (it pivots
        # a little between the fingers when its end leaves the table).
        yield Waypoint(self._holding(grasp, 0.0, RAISE), name="beside_cube", anchor=cube)
        yield Waypoint(self._holding(grasp, 0.0, 0.0), linear=True, name="lower_stick", anchor=cube)
        shift = SQUARES[0][0] + DRAG_END_BEYOND_TARGET - self._stick_end()[0]
        yield Waypoint(self._holding(grasp, shift, 0.0), ignore_collisions=True, linear=True, name="drag",
                       anchor=target)

    def _stick_end(self) -> np.ndarray:
        """Task-frame point for the stick's far end before the drag: FACE_CLEARANCE beyond the
        cube's far (+x) side, END_BEYOND past its +y side, END_HEIGHT above the table."""
        cube = self.task_pose.inv() * self.cube.pose.sp
        reach = CUBE_EDGE / 2 * (abs(np.cos(CUBE_YAW)) + abs(np.sin(CUBE_YAW)))  # the yawed cube's half extent
        return np.array([cube.p[0] + reach + STICK_WIDTH / 2 + FACE_CLEARANCE, cube.p[1] + reach + END_BEYOND,
                         END_HEIGHT])

    def _holding(self, grasp: sapien.Pose, shift_x: float, raise_z: float) -> sapien.Pose:
        """TCP pose holding the stick in the vertical plane along the task's +y, sloping down
        DRAG_SLOPE to its far end at :meth:`_stick_end` moved by (``shift_x``, 0, ``raise_z``) in the
        task frame; the fingers close along the task's x, the approach pointing down."""
        origin, along_hand, far = self._stick_in_hand(grasp)
        task = self.task_pose.to_transformation_matrix()[:3, :3]   # task axes in the world (columns)
        down_y = np.array([0.0, np.cos(DRAG_SLOPE), -np.sin(DRAG_SLOPE)])  # task frame, towards the far end
        stick_origin = self._stick_end() + [shift_x, 0.0, raise_z] - far * down_y
        for closing in (task[:, 0], -task[:, 0]):
            rotation = hand_rotation_between((along_hand, np.array([0.0, 1.0, 0.0])), (task @ down_y, closing))
            if rotation[2, 2] < 0:
                break
        return pose_from_matrix(rotation, (self.task_pose * sapien.Pose(p=stick_origin)).p - rotation @ origin)
