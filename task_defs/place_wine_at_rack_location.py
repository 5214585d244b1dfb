"""place_wine_at_rack_location — lay the wine bottle in the left, middle or right slot of the rack.

Variations (3, RLBench order): 0 middle, 1 left, 2 right (slot x = 0.051, 0.170, -0.065 in the
task frame; left is farther from the robot).
Randomisation: none inside the task; whole-task yaw in [-pi/4, pi/4].
Scene: a dynamic wine bottle (6 cm wide, 24.7 cm tall, 0.15 kg; a body, a conical shoulder and
a 2.7 cm neck) standing at (0.099, -0.284); a static wooden rack 0.355 m along x spanning y 0.155
.. 0.395: per slot two upright 1 x 24 x 5 cm plates on 4 cm cross beams, 4 cm apart, so a bottle
lies along y on their inner top edges with its axis at z 0.113; a back board and two end posts.
Success: nothing grasped AND the bottle overlaps the chosen slot's sensor, a horizontal cylinder
of radius 0.02 m along y from 0.175 to 0.375 at z 0.113 (RLBench's ``success_<location>``).
Expert (5 waypoints, as RLBench's): 7 cm before the neck, the hand horizontal, open; at the neck
0.222 m up, close; lift 2.5 cm (ignore_collisions); in front of the slot at (x_slot, -0.08,
0.174), the hand turned to point down so the bottle lies along +y, bottom first, sloping 5 deg
down to its bottom; slide along +y to (x_slot, 0.15, 0.174) (ignore_collisions), open: the
bottle drops 4-6 cm onto the slot's plates. If the bottle has sagged in the grip, the slide is
raised so the bottle's bottom stays at its planned height (0.155) above the plates.
Deviations: RLBench attaches the grasped bottle; here the pads hold its neck by friction (a light
0.15 kg bottle, its island solved with 40 PhysX position iterations, sags 0-3 deg in the grip).
So the turn to the slot is planned with collision checks, the held bottle counted (RLBench
ignores collisions there and its attached bottle may pass through the table), and the slide's
height follows the bottle's measured slope (up to 0.21 m for a 15 deg sag, seen in ~2 % of
episodes). The approach starts 7 cm (RLBench 5 cm) from the neck: a planned path to 5 cm passes
close enough for the arm's tracking lag to knock the bottle over. RLBench tips the
hand 15 deg, which puts the bottle's bottom rim level with the plates' tops: ours slopes 5 deg so
the bottle clears them by 3.5 cm while it slides in, and it stops at y -0.08 (RLBench -0.05) in
front of the slot so its bottom is clear of the rack. RLBench approaches the neck along the task's
+x; ours along the task's +x turned 10 deg anticlockwise: over the yaws the footprint admits that
keeps the approach 20-60 deg anticlockwise of the line from the robot base (pointing straight away
from the robot, the arm's IK from its start can end on a twisted branch and swing the bottle). The
rack is our design at RLBench's slot positions and plate sizes (its visual meshes are not reused).
Frames: the three neck poses are fixed in the bottle's frame (anchor ``wine_bottle``; it stands
unturned in the task frame) and the two at the slot in the rack's (``wine_rack``); no choice
depends on the robot. An earlier rule turned the approach with the direction from the robot base
(continuous, it could not flip); seeds 2000-2029 with a task-frame heading 9 deg clockwise of the
task's +x (the mean of that rule) lost one to such a twisted grasp, 10 deg anticlockwise none.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.hand import grasping
from polarnet_ms.sim.poses import about_x, pose_from_matrix, task_local, yaw_of
from polarnet_ms.sim.shelves import BOTTLE, RACK, build_wine_bottle, build_wine_rack
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("middle", "left", "right")  # the rack's slots 0, 1, 2
TEMPLATES = ("stack the wine bottle to the {slot} of the rack", "slide the bottle onto the {slot} part of the rack",
             "put the wine on the {slot}", "leave the wine on the {slot} section of the shelf",
             "grasp the bottle and put it away on the {slot}")
BOTTLE_AT = (0.099, -0.284)                      # bottle bottom centre, task frame
GRASP_Z, APPROACH, LIFT = 0.222, 0.07, 0.025     # neck grasp height; approach distance; lift
SLOT_TCP_Z, SLOT_FRONT_Y, SLOT_IN_Y = 0.174, -0.08, 0.15
SLOPE = np.deg2rad(5.0)                          # the carried bottle's slope down towards its bottom
SENSOR_Y, SENSOR_RADIUS, SENSOR_HALF_LENGTH = 0.275, 0.02, 0.10
ALONG_TASK_Y = about_x(np.pi / 2)   # cylinder axis z -> y


def hand_along(approach, bottom) -> sapien.Pose:
    """TCP rotation with its approach (tool z) along ``approach`` and the bottle's axis, towards
    its bottom, along tool x (the fingers then close along tool y)."""
    z, x = np.asarray(approach, dtype=np.float64), np.asarray(bottom, dtype=np.float64)
    return pose_from_matrix(np.column_stack([x, np.cross(z, x), z]))


# In the task frame: approach down, tipped SLOPE towards -y, the bottle's bottom towards +y sloping down.
INTO_SLOT = hand_along((0.0, -np.sin(SLOPE), -np.cos(SLOPE)), (0.0, np.cos(SLOPE), -np.sin(SLOPE)))
# The side grasp's approach, horizontal: the task's +x turned this much anticlockwise (RLBench: the
# task's +x), fixed in the rack's and the bottle's frame.
APPROACH_TURN = np.deg2rad(10.0)


def side_grasp(task_pose: sapien.Pose) -> sapien.Pose:
    """World TCP rotation for a horizontal grasp of the standing bottle's neck, bottom down."""
    heading = yaw_of(task_pose) + APPROACH_TURN
    return hand_along((np.cos(heading), np.sin(heading), 0.0), (0.0, 0.0, -1.0))


@register_task("place_wine_at_rack_location")
class PlaceWineAtRackLocation(RLBenchEnv):
    variations = Variations.product(TEMPLATES, slot=OPTIONS)
    base_rotation_bounds = (-np.pi / 4, np.pi / 4)
    task_bounds = ((RACK.x_range[0], RACK.x_range[1]), (BOTTLE_AT[1] - BOTTLE.body_radius, RACK.back_y + 0.01))

    def load_task(self):
        self.bottle = build_wine_bottle(self.scene)
        self.rack = build_wine_rack(self.scene)

    def init_episode(self, values, rng):
        self.slot = OPTIONS.index(values.slot)  # into RACK.slot_x
        self.rack.set_pose(self.task_pose)
        self.bottle.set_pose(task_local(self.task_pose, (*BOTTLE_AT, 0.0)))
        self.bottle.set_linear_velocity(np.zeros(3))
        self.bottle.set_angular_velocity(np.zeros(3))
        slot = task_local(self.task_pose, (RACK.slot_x[self.slot], SENSOR_Y, RACK.slot_z)) * ALONG_TASK_Y
        sensor = Volume(slot, radius=SENSOR_RADIUS, half_height=SENSOR_HALF_LENGTH)
        return ConditionSet([NothingGrasped(self.agent, self.graspable()), DetectedIn(self.bottle, sensor)])

    def graspable(self):
        return [self.bottle]

    def expert(self):
        neck = (self.bottle.pose.sp * sapien.Pose(p=[0.0, 0.0, GRASP_Z])).p     # world (3,)
        grasp = side_grasp(self.task_pose)
        approach = grasp.to_transformation_matrix()[:3, 2]
        bottle, rack = self.bottle.name, self.rack.name
        yield Waypoint(sapien.Pose(neck - APPROACH * approach, grasp.q), gripper=1.0, name="before_neck",
                       anchor=bottle)
        yield Waypoint(sapien.Pose(neck, grasp.q), gripper=0.0, name="grasp_neck", anchor=bottle)
        yield Waypoint(sapien.Pose(neck + [0.0, 0.0, LIFT], grasp.q), ignore_collisions=True, name="lift",
                       anchor=bottle)
        x_slot = RACK.slot_x[self.slot]
        yield Waypoint(task_local(self.task_pose, (x_slot, SLOT_FRONT_Y, SLOT_TCP_Z)) * INTO_SLOT, name="before_slot",
                       anchor=rack)
        yield Waypoint(task_local(self.task_pose, (x_slot, SLOT_IN_Y, self._slide_height())) * INTO_SLOT, gripper=1.0,
                       ignore_collisions=True, name="into_slot", anchor=rack)

    def _slide_height(self) -> float:
        """Task-frame TCP height for the slide that keeps the bottle's bottom at its planned height
        (SLOPE below the TCP) however far it has sagged in the grip since the grasp; the planned
        height while it is not held (the reset's reachability check)."""
        if not grasping(self.agent, self.bottle):
            return SLOT_TCP_Z
        tcp, bottom = (self.task_pose.inv() * pose for pose in (self.agent.tcp.pose.sp, self.bottle.pose.sp))
        return max(SLOT_TCP_Z, SLOT_TCP_Z - GRASP_Z * np.sin(SLOPE) + tcp.p[2] - bottom.p[2])
