"""light_bulb_in — take the bulb from the stand of the named colour and put it into the lamp.

Variations (20, RLBench order): the target stand's colour is RLBench colour ``index``; the target
is ``bulb_holder{index % 2}`` with its bulb.
Randomisation: both stands are sampled on a 0.333 x 0.298 m boundary centred at (0, 0.255) (min
distance 0.01 m; round, so placed by their axis-aligned square footprint with the yaw, +-pi,
drawn apart), each carrying its bulb; the other stand gets a colour drawn uniformly
from the 19 other indices; whole-task yaw +-pi.
Scene: a static lamp at (0.033, 0.002): a 9.4 cm foot, a stem and a socket cup whose tube (3.3 cm
wide, 4 mm wider than a bulb's base) runs from its floor 0.281 m above the table to its rim at
0.317 m; two static stands (9.9 cm wide, 2.2 cm tall, a 4 mm collar round the base's seat); two
dynamic bulbs (6.8 cm wide, 10.6 cm tall: a 2.6 cm metal base, a neck, a glass ball).
Success: nothing grasped AND the target bulb overlaps RLBench's ``success`` sensor inside the
socket (a 2 x 2 cm box from 0.279 to 0.314 m above the table): the bulb stands in the socket; one
resting on the rim (base at 0.317 m) does not count.
Expert (7 waypoints, RLBench's): 0.151 m above the glass, open; straight down to the glass, close
(linear, ignore_collisions); lift over the stands' boundary centre (linear, ignore_collisions); above the lamp;
lower (ignore_collisions); a straight descent into the socket turning 166 deg clockwise seen from
above (the screw; linear, ignore_collisions), open; back up. Lift, above-lamp and retreat put the
TCP 0.165 m above its seated height (task z 0.518), the screw starts 0.13 m above it.
Deviations: no thread: the socket is a plain tube, so the "screw" is the hand's 166 deg turn while
the bulb slides down into it (as close_jar twists its lid); the bulb seats by gravity and the
success rule is RLBench's. RLBench's heights (lift/above 0.421, lower 0.384, screw 0.348) are
raised: our straight-line planner takes 1 cm steps of at most 0.25 rad, so a 166 deg turn needs
>= 12 cm of descent, and a joint-space move to the turned pose jumps to another arm branch (the
IK's nearest solution) and swings the bulb. The glass is a 16-sided ball with a vertical equator
band so the flat finger pads pinch it at its centre (RLBench: 1 cm above; it attaches the bulb
instead); the hand yaw is chosen among the band's equivalent pinches to centre the wrist joint
over the turn. The screw ignores collisions (our planner counts the held bulb as part of the hand). The grasp
and the lift are straight lines: a joint-space descent bows sideways and the open fingers (6 mm
clear of the glass on each side) knock the bulb over; a joint-space lift drags the base sideways
against the stand's collar, which tilts the bulb in the pinch.
Known expert failure (~5 % of seeds): with the target stand next to the lamp and the lamp between
it and the robot, the forearm meets the lamp during the grasp descent (collisions ignored there,
as in RLBench; the reset only checks reachability).
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.blocks import sensor_box
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped
from polarnet_ms.sim.lamp_and_safe import BULB, HOLDER, LAMP, build_bulb, build_holder, build_lamp
from polarnet_ms.sim.poses import task_local, wrist_centred_yaw, yaw_of, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.waypoints import TOP_DOWN, Waypoint

LAMP_XY = (0.033, 0.002)
BOUNDARY_CENTRE, BOUNDARY_HALF = (0.0, 0.255), (0.1665, 0.149)
SENSOR_EDGE, SENSOR_Z0, SENSOR_HEIGHT = 0.02, 0.279, 0.035
TWIST = -np.deg2rad(166.0)      # about world z: clockwise seen from above
ABOVE_GLASS = 0.151
# The screw is a straight descent (``linear``) turning TWIST: our Cartesian planner takes 1 cm
# steps of at most 0.25 rad each, so the turn needs >= 12 cm of travel (a joint-space move picks
# another arm branch and swings the bulb). Heights are TCP heights above the seated pose.
SCREW_FROM = 0.13               # where the screw starts (the base 9.5 cm over the rim)
HIGH = 0.165                    # lift, above the lamp and retreat
SEAT_GAP = 0.002                # the screw stops this much above the seated pose: the bulb drops onto the floor


@register_task("LightBulbIn-v1")
class LightBulbIn(RLBenchEnv):
    task_name = "light_bulb_in"
    variation_count = 20
    task_bounds = ((-0.1665, 0.1665), (LAMP_XY[1] - LAMP.foot_radius, BOUNDARY_CENTRE[1] + BOUNDARY_HALF[1]))

    def load_task(self):
        self.lamp = build_lamp(self.scene)
        self.holders = [build_holder(self.scene, f"bulb_holder{k}") for k in range(2)]
        self.bulbs = [build_bulb(self.scene, f"bulb_phys{k}") for k in range(2)]

    @classmethod
    def instructions(cls, variation):
        colour = COLORS[variation][0]
        return [f"screw in the {colour} light bulb",
                f"screw the light bulb from the {colour} holder into the lamp",
                f"pick up the light bulb from the {colour} stand, lift it up to just above the lamp, then screw it "
                f"down into the lamp in a clockwise fashion",
                f"put the light bulb from the {colour} casing into the lamp"]

    def init_episode(self, variation, rng):
        self.target = self.bulbs[variation % 2]
        other = int(rng.choice([k for k in range(len(COLORS)) if k != variation]))
        set_color(self.holders[variation % 2], COLORS[variation][1])
        set_color(self.holders[1 - variation % 2], COLORS[other][1])
        self.lamp.set_pose(task_local(self.task_pose, (*LAMP_XY, 0.0)))
        boundary = SpawnBoundary(centre=BOUNDARY_CENTRE, half_size=BOUNDARY_HALF)
        for holder, bulb in zip(self.holders, self.bulbs):
            # A round stand: its footprint is the same square at any yaw, so the yaw is drawn apart.
            xy, _ = boundary.sample(rng, (HOLDER.radius, HOLDER.radius), yaw_range=(0.0, 0.0), min_distance=0.01)
            yaw = rng.uniform(-np.pi, np.pi)
            holder.set_pose(task_local(self.task_pose, (*xy, 0.0), yaw))
            bulb.set_pose(task_local(self.task_pose, (*xy, HOLDER.floor), yaw))
            bulb.set_linear_velocity(np.zeros(3))
            bulb.set_angular_velocity(np.zeros(3))
        socket = sensor_box(self.task_pose, LAMP_XY, (SENSOR_EDGE, SENSOR_EDGE), SENSOR_Z0, SENSOR_HEIGHT)
        return ConditionSet([DetectedIn(self.target, socket), NothingGrasped(self.agent, self.graspable())])

    def graspable(self):
        return list(self.bulbs)

    def expert(self):
        up = np.array([0.0, 0.0, 1.0])
        bulb = self.target.pose.sp
        lamp = task_local(self.task_pose, (*LAMP_XY, 0.0)).p
        # Fingers close across a pair of the glass band's faces (normals midway between its vertices).
        yaw = wrist_centred_yaw(yaw_of(bulb) + BULB.face_period / 2, lamp, TWIST, period=BULB.face_period)
        down = (yaw_pose([0, 0, 0], yaw) * TOP_DOWN).q
        screwed = (yaw_pose([0, 0, 0], yaw + TWIST) * TOP_DOWN).q
        glass = bulb.p + BULB.glass_centre * up
        seated = lamp + (LAMP.socket_floor + BULB.glass_centre) * up    # TCP with the base on the socket floor
        yield Waypoint(sapien.Pose(glass + ABOVE_GLASS * up, down), gripper=1.0, name="above_bulb")
        yield Waypoint(sapien.Pose(glass, down), gripper=0.0, ignore_collisions=True, linear=True, name="grasp_bulb")
        lift = task_local(self.task_pose, (*BOUNDARY_CENTRE, 0.0)).p
        yield Waypoint(sapien.Pose([*lift[:2], seated[2] + HIGH], down), ignore_collisions=True, linear=True,
                       name="lift")
        yield Waypoint(sapien.Pose(seated + HIGH * up, down), name="above_lamp")
        yield Waypoint(sapien.Pose(seated + SCREW_FROM * up, down), ignore_collisions=True, name="lower")
        yield Waypoint(sapien.Pose(seated + SEAT_GAP * up, screwed), gripper=1.0, ignore_collisions=True, linear=True,
                       name="screw_in")
        yield Waypoint(sapien.Pose(seated + HIGH * up, screwed), name="retreat")
