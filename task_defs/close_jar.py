"""close_jar — put the lid on the jar of the named colour and give it a quarter twist.

Variations (20, RLBench order): the target jar's colour is RLBench colour ``index``; the target is
``jar{index % 2}``.
Randomisation: both jars are sampled on a 0.333 x 0.373 m boundary centred at (0, -0.089) (min
distance 0.01 m, yaw +-pi); the other jar gets a colour drawn uniformly from the 19 other
indices; the white lid always starts at (0.043, 0.277); whole-task yaw in [-0.6 pi, 0.6 pi]. The lid
and the jars are round, so the lid's and the target jar's frames are then turned about their axes
(the scene is unchanged) to point their x axes from the lid to the target jar, as the layout shows it.
Scene: two static jars (9 cm wide, 10.8 cm tall: a body and a 4.8 cm neck, frame 5.1 cm above the
table) and a 6.5 cm, 2 cm tall cap lid (a disk over a skirt that slips over the neck with 4.5 mm
of radial play).
Success: nothing grasped AND the lid overlaps a 0.05 x 0.05 x 0.02 m box starting 0.05 m above
the target jar's frame (RLBench's moved ``success`` sensor), i.e. the lid sits on the target jar.
Expert (6 waypoints, RLBench's): 0.17 m above the lid, open; at the lid, close (ignore_collisions);
back to 0.17 m (ignore_collisions); 0.125 m above the target jar; 6.1 cm lower
(ignore_collisions); the same position twisted +90 deg about the downward approach axis
(clockwise seen from above, ignore_collisions), open. The first three are rigid in the lid's frame
(anchor ``jar_lid0``), the last three in the target jar's (anchor ``jar0`` / ``jar1``): the hand's
+x (the wrist camera's side) points from the lid to the target jar in every scene, which centres
the wrist's last joint over the twist for the middle of the task's yaw range. Every move is a
straight Cartesian line (``linear``, the twist included, so that it turns the short way), which the
reset checks with 0.1 rad kept from the joint limits; a placement where one has no continuous IK is
re-drawn (about 4 placements in 10).
Deviations: the lid is not screwed on (no thread); it must be lowered over the neck and is
twisted as RLBench's demo does; success is the spec's rule. RLBench fixes the hand's yaw to the
task's (euler (-pi, 0, -pi)); ours follows the lid-to-jar line, which the point cloud shows (the
task's own yaw it does not). The renderable light-cyan spawn plane of RLBench's model is not drawn.
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.kitchen import JAR, build_jar, build_lid
from polarnet_ms.sim.poses import about_z, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

LID_AT = np.array([0.043, 0.277, JAR.lid_height / 2])   # lid centre in the task frame
TWIST = -np.pi / 2                                       # about the jar's z: +90 deg about the downward tool z
# The hand's yaw in the lid's and the target jar's frames, whose x axes point from the lid to the target
# jar: TOP_DOWN turned by pi puts the hand's +x (the wrist camera's side) along them.
HAND_YAW = np.pi
# TCP on the lid, from its centre: fingertips (9.5 mm past the TCP) 4.5 mm above the lid's bottom.
GRASP_ABOVE_CENTRE = 0.004

TEMPLATES = ("close the {colour} jar", "screw on the {colour} jar lid",
             "grasping the lid, lift it from the table and use it to seal the {colour} jar",
             "pick up the lid from the table and put it on the {colour} jar")


@register_task("close_jar")
class CloseJar(RLBenchEnv):
    # RLBench: colour i paints jar i % 2, the target; the other jar gets another colour.
    variations = Variations.listed(TEMPLATES, ["colour", "jar"], [(c, i % 2) for i, c in enumerate(COLORS)])
    base_rotation_bounds = (-0.6 * np.pi, 0.6 * np.pi)
    task_bounds = ((-0.1665, 0.1665), (-0.2755, 0.31))  # the jar boundary and the lid
    feasibility_joint_margin = 0.1  # rad: a line accepted at reset must not break from the arm's actual start

    def load_task(self):
        self.jars = [build_jar(self.scene, f"jar{k}") for k in range(2)]
        self.lid = build_lid(self.scene, "jar_lid0")

    def init_episode(self, values, rng):
        self.target = self.jars[values.jar]
        other = int(rng.choice([k for k, c in enumerate(COLORS) if c != values.colour]))
        set_color(self.target, values.colour.rgb)
        set_color(self.jars[1 - values.jar], COLORS[other].rgb)
        boundary = SpawnBoundary(centre=(0.0, -0.089), half_size=(0.1665, 0.1865))
        drawn = [boundary.sample(rng, (JAR.body_radius, JAR.body_radius), min_distance=0.01) for _ in self.jars]
        # The lid and the jars are round: the lid's and the target jar's frames are turned (the scene is the
        # same) so that their x axes point from the lid to the target jar, as the layout shows it.
        towards = drawn[values.jar][0] - LID_AT[:2]
        facing = float(np.arctan2(towards[1], towards[0]))
        for jar, (xy, yaw) in zip(self.jars, drawn):
            jar.set_pose(self.task_pose * yaw_pose([xy[0], xy[1], JAR.frame_z], facing if jar is self.target else yaw))
        self.lid.set_pose(self.task_pose * yaw_pose(LID_AT, facing))
        self.lid.set_linear_velocity(np.zeros(3))
        self.lid.set_angular_velocity(np.zeros(3))
        sensor = Volume(self.target.pose.sp * sapien.Pose(p=[0, 0, 0.05 + 0.01]), half_size=(0.025, 0.025, 0.01))
        return ConditionSet([NothingGrasped(self.agent, self.graspable()), DetectedIn(self.lid, sensor)])

    def graspable(self):
        return [self.lid]

    def expert(self):
        lid, jar = self.lid.pose.sp, self.target.pose.sp
        lid_name, jar_name = self.lid.name, self.target.name

        def at(frame, z, turn=0.0):
            return frame * about_z(turn, [0.0, 0.0, z]) * about_z(HAND_YAW) * TOP_DOWN

        yield Waypoint(at(lid, 0.17), gripper=1.0, linear=True, name="above_lid", anchor=lid_name)
        yield Waypoint(at(lid, GRASP_ABOVE_CENTRE), gripper=0.0, ignore_collisions=True, linear=True,
                       name="grasp_lid", anchor=lid_name)
        yield Waypoint(at(lid, 0.17), ignore_collisions=True, linear=True, name="lift", anchor=lid_name)
        yield Waypoint(at(jar, 0.125), linear=True, name="above_jar", anchor=jar_name)
        yield Waypoint(at(jar, 0.064), ignore_collisions=True, linear=True, name="lower", anchor=jar_name)
        yield Waypoint(at(jar, 0.064, TWIST), gripper=1.0, ignore_collisions=True, linear=True, name="twist",
                       anchor=jar_name)
