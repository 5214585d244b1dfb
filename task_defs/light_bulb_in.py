"""light_bulb_in — take the bulb from the stand of the named colour and put it into the lamp.

Variations (20, RLBench order): the target stand's colour is RLBench colour ``index``; the target
is ``bulb_holder{index % 2}`` with its bulb.
Randomisation: both stands are sampled on a 0.333 x 0.298 m boundary centred at (0, 0.255) (min
distance 0.01 m; round, so placed by their axis-aligned square footprint with the yaw, +-pi,
drawn apart), each carrying its bulb; the other stand gets a colour drawn uniformly
from the 19 other indices; whole-task yaw +-pi. The lamp and the bulbs are round, so the lamp's
frame is then turned about its axis (the scene is unchanged) to point its x axis from the target's
stand to the lamp, as the layout shows it, and the target bulb is turned to match (half a glass face
behind that line, so that the hand below pinches a pair of its faces).
Scene: a static lamp at (0.033, 0.002): a 9.4 cm foot, a stem and a socket cup whose tube (3.3 cm
wide, 4 mm wider than a bulb's base) runs from its floor 0.281 m above the table to its rim at
0.317 m; two static stands (9.9 cm wide, 2.2 cm tall, a 4 mm collar round the base's seat); two
dynamic bulbs (6.8 cm wide, 10.6 cm tall: a 2.6 cm metal base, a neck, a glass ball).
Success: nothing grasped AND the target bulb overlaps RLBench's ``success`` sensor inside the
socket (a 2 x 2 cm box from 0.279 to 0.314 m above the table): the bulb stands in the socket; one
resting on the rim (base at 0.317 m) does not count.
Expert (7 waypoints, RLBench's): 0.151 m above the glass, open; straight down to the glass, close
(ignore_collisions); straight up (ignore_collisions); above the lamp; lower (ignore_collisions); a
straight descent into the socket turning 166 deg clockwise seen from above (the screw;
ignore_collisions), open; back up (ignore_collisions). Lift, above-lamp and retreat put the TCP
0.165 m above its seated height (task z 0.518), the screw starts 0.13 m above it. The first three
are rigid in the target bulb's frame (anchor ``bulb_phys0`` / ``bulb_phys1``), the rest in the lamp's
(anchor ``lamp_base``): the hand's +x (the wrist camera's side) points from the target's stand to
the lamp in every scene. Every move is a straight Cartesian line (``linear``), as the reset checks
it; a placement where one has no continuous IK is re-drawn: about 3 placements in 4, as the wrist's
last joint (332 deg of travel) must fit the 166 deg screw and the turn from the start pose.
Deviations: no thread: the socket is a plain tube, so the "screw" is the hand's 166 deg turn while
the bulb slides down into it (as close_jar twists its lid); the bulb seats by gravity and the
success rule is RLBench's. RLBench's heights (lift/above 0.421, lower 0.384, screw 0.348) are
raised: our straight-line planner takes 1 cm steps of at most 0.25 rad, so a 166 deg turn needs
>= 12 cm of descent, and a joint-space move to the turned pose jumps to another arm branch (the
IK's nearest solution) and swings the bulb. The glass is a 16-sided ball with a vertical equator
band so the flat finger pads pinch it at its centre (RLBench: 1 cm above; it attaches the bulb
instead). The screw ignores collisions (our planner counts the held bulb as part of the hand), and
so does the retreat (the open fingers stay 6 mm from the glass, inside the planner's 1 cm
clearance). The grasp and the lift must be straight lines: a joint-space descent bows sideways and
the open fingers (6 mm clear of the glass on each side) knock the bulb over; a joint-space lift
drags the base sideways against the stand's collar, which tilts the bulb in the pinch. RLBench
lifts over the stands' boundary centre; ours lifts straight up, in the bulb's frame.
Known expert failure: with the target stand next to the lamp and the lamp between it and the
robot, the forearm can meet the lamp during the grasp descent (collisions ignored there, as in
RLBench); 5 % of seeds 2000-2099 with the wrist-centred hand, none since the hand follows the layout.
"""

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, sensor_box
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.lamp_and_safe import BULB, HOLDER, LAMP, build_bulb, build_holder, build_lamp
from polarnet_ms.sim.poses import about_z, task_local
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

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
# The hand's yaw in the lamp's frame, whose x axis points from the target's stand to the lamp: TOP_DOWN
# turned by pi puts the hand's +x (the wrist camera's side) toward the lamp. The target bulb is turned
# half a glass face behind that line, so the same hand pinches a pair of its faces.
HAND_YAW = np.pi
GRASP_YAW = HAND_YAW + BULB.face_period / 2     # the hand's yaw in the target bulb's frame

TEMPLATES = ("screw in the {colour} light bulb", "screw the light bulb from the {colour} holder into the lamp",
             "pick up the light bulb from the {colour} stand, lift it up to just above the lamp, then screw it "
             "down into the lamp in a clockwise fashion",
             "put the light bulb from the {colour} casing into the lamp")


@register_task("light_bulb_in")
class LightBulbIn(RLBenchEnv):
    # RLBench: colour i paints holder i % 2, whose bulb is the target; the other holder gets another colour.
    variations = Variations.listed(TEMPLATES, ["colour", "holder"], [(c, i % 2) for i, c in enumerate(COLORS)])
    task_bounds = ((-0.1665, 0.1665), (LAMP_XY[1] - LAMP.foot_radius, BOUNDARY_CENTRE[1] + BOUNDARY_HALF[1]))

    def load_task(self):
        self.lamp = build_lamp(self.scene)
        self.holders = [build_holder(self.scene, f"bulb_holder{k}") for k in range(2)]
        self.bulbs = [build_bulb(self.scene, f"bulb_phys{k}") for k in range(2)]

    def init_episode(self, values, rng):
        self.target = self.bulbs[values.holder]
        other = int(rng.choice([k for k, c in enumerate(COLORS) if c != values.colour]))
        set_color(self.holders[values.holder], values.colour.rgb)
        set_color(self.holders[1 - values.holder], COLORS[other].rgb)
        boundary = SpawnBoundary(centre=BOUNDARY_CENTRE, half_size=BOUNDARY_HALF)
        stands = []
        for holder in self.holders:
            # A round stand: its footprint is the same square at any yaw, so the yaw is drawn apart.
            xy, _ = boundary.sample(rng, (HOLDER.radius, HOLDER.radius), yaw_range=(0.0, 0.0), min_distance=0.01)
            stands.append((xy, rng.uniform(-np.pi, np.pi)))
        # The lamp and the bulbs are round: the lamp's frame is turned (the scene is the same) to point its x
        # axis from the target's stand to the lamp, as the layout shows it, and the target bulb to match.
        towards = np.asarray(LAMP_XY) - stands[values.holder][0]
        facing = float(np.arctan2(towards[1], towards[0]))
        self.lamp.set_pose(task_local(self.task_pose, (*LAMP_XY, 0.0), facing))
        for holder, bulb, (xy, yaw) in zip(self.holders, self.bulbs, stands):
            holder.set_pose(task_local(self.task_pose, (*xy, 0.0), yaw))
            bulb_yaw = facing + HAND_YAW - GRASP_YAW if bulb is self.target else yaw
            bulb.set_pose(task_local(self.task_pose, (*xy, HOLDER.floor), bulb_yaw))
            bulb.set_linear_velocity(np.zeros(3))
            bulb.set_angular_velocity(np.zeros(3))
        socket = sensor_box(self.task_pose, LAMP_XY, (SENSOR_EDGE, SENSOR_EDGE), SENSOR_Z0, SENSOR_HEIGHT)
        return ConditionSet([DetectedIn(self.target, socket), NothingGrasped(self.agent, self.graspable())])

    def graspable(self):
        return list(self.bulbs)

    def expert(self):
        bulb, lamp = self.target.pose.sp, self.lamp.pose.sp
        bulb_name, lamp_name = self.target.name, self.lamp.name
        seated = LAMP.socket_floor + BULB.glass_centre      # TCP height over the lamp's foot, the base on the floor

        def at(frame, z, yaw, turn=0.0):
            return frame * about_z(turn, [0.0, 0.0, z]) * about_z(yaw) * TOP_DOWN

        on_bulb = dict(linear=True, anchor=bulb_name)
        yield Waypoint(at(bulb, BULB.glass_centre + ABOVE_GLASS, GRASP_YAW), gripper=1.0, name="above_bulb",
                       **on_bulb)
        yield Waypoint(at(bulb, BULB.glass_centre, GRASP_YAW), gripper=0.0, ignore_collisions=True, name="grasp_bulb",
                       **on_bulb)
        # Straight up out of the stand, to the height of the moves over the lamp (the bulb stands on the stand's floor).
        yield Waypoint(at(bulb, seated + HIGH - HOLDER.floor, GRASP_YAW), ignore_collisions=True, name="lift",
                       **on_bulb)
        on_lamp = dict(linear=True, anchor=lamp_name)
        yield Waypoint(at(lamp, seated + HIGH, HAND_YAW), name="above_lamp", **on_lamp)
        yield Waypoint(at(lamp, seated + SCREW_FROM, HAND_YAW), ignore_collisions=True, name="lower", **on_lamp)
        yield Waypoint(at(lamp, seated + SEAT_GAP, HAND_YAW, TWIST), gripper=1.0, ignore_collisions=True,
                       name="screw_in", **on_lamp)
        yield Waypoint(at(lamp, seated + HIGH, HAND_YAW, TWIST), ignore_collisions=True, name="retreat", **on_lamp)
