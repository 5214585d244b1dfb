"""close_jar — put the lid on the jar of the named colour and give it a quarter twist.

Variations (20, RLBench order): the target jar's colour is RLBench colour ``index``; the target is
``jar{index % 2}``.
Randomisation: both jars are sampled on a 0.333 x 0.373 m boundary centred at (0, -0.089) (min
distance 0.01 m, yaw +-pi); the other jar gets a colour drawn uniformly from the 19 other
indices; the white lid always starts at (0.043, 0.277); whole-task yaw in [-0.6 pi, 0.6 pi].
Scene: two static jars (9 cm wide, 10.8 cm tall: a body and a 4.8 cm neck, frame 5.1 cm above the
table) and a 6.5 cm, 2 cm tall cap lid (a disk over a skirt that slips over the neck with 4.5 mm
of radial play).
Success: nothing grasped AND the lid overlaps a 0.05 x 0.05 x 0.02 m box starting 0.05 m above
the target jar's frame (RLBench's moved ``success`` sensor), i.e. the lid sits on the target jar.
Expert (6 waypoints, RLBench's): 0.17 m above the lid, open; at the lid, close (ignore_collisions);
back to 0.17 m (ignore_collisions); 0.125 m above the target jar; 6.1 cm lower
(ignore_collisions); the same position twisted +90 deg about the downward approach axis
(clockwise seen from above, ignore_collisions), open.
Deviations: the lid is not screwed on (no thread); it must be lowered over the neck and is
twisted as RLBench's demo does; success is the spec's rule. RLBench fixes the hand's yaw to the
task's (euler (-pi, 0, -pi)); the lid and jars are round, so our expert may flip it by pi about
the approach axis (the same grasp) to centre the wrist joint over the twist. The renderable
light-cyan spawn plane of RLBench's model is not drawn.
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.kitchen import JAR, build_jar, build_lid
from polarnet_ms.sim.poses import wrist_centred_yaw, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.waypoints import TOP_DOWN, Waypoint

LID_AT = np.array([0.043, 0.277, JAR.lid_height / 2])   # lid centre in the task frame
TWIST = -np.pi / 2                                       # about world z: +90 deg about the downward tool z
# TCP on the lid, from its centre: fingertips (9.5 mm past the TCP) 4.5 mm above the lid's bottom.
GRASP_ABOVE_CENTRE = 0.004


@register_task("CloseJar-v1")
class CloseJar(RLBenchEnv):
    task_name = "close_jar"
    variation_count = 20
    base_rotation_bounds = (-0.6 * np.pi, 0.6 * np.pi)
    task_bounds = ((-0.1665, 0.1665), (-0.2755, 0.31))  # the jar boundary and the lid

    def load_task(self):
        self.jars = [build_jar(self.scene, f"jar{k}") for k in range(2)]
        self.lid = build_lid(self.scene, "jar_lid0")

    @classmethod
    def instructions(cls, variation):
        colour = COLORS[variation][0]
        return [f"close the {colour} jar", f"screw on the {colour} jar lid",
                f"grasping the lid, lift it from the table and use it to seal the {colour} jar",
                f"pick up the lid from the table and put it on the {colour} jar"]

    def init_episode(self, variation, rng):
        self.target = self.jars[variation % 2]
        other = int(rng.choice([k for k in range(len(COLORS)) if k != variation]))
        set_color(self.target, COLORS[variation][1])
        set_color(self.jars[1 - variation % 2], COLORS[other][1])
        boundary = SpawnBoundary(centre=(0.0, -0.089), half_size=(0.1665, 0.1865))
        for jar in self.jars:
            xy, yaw = boundary.sample(rng, (JAR.body_radius, JAR.body_radius), min_distance=0.01)
            jar.set_pose(self.task_pose * yaw_pose([xy[0], xy[1], JAR.frame_z], yaw))
        self.lid.set_pose(self.task_pose * sapien.Pose(p=LID_AT))
        self.lid.set_linear_velocity(np.zeros(3))
        self.lid.set_angular_velocity(np.zeros(3))
        sensor = Volume(self.target.pose.sp * sapien.Pose(p=[0, 0, 0.05 + 0.01]), half_size=(0.025, 0.025, 0.01))
        return ConditionSet([NothingGrasped(self.agent, self.graspable()), DetectedIn(self.lid, sensor)])

    def graspable(self):
        return [self.lid]

    def expert(self):
        up = np.array([0.0, 0.0, 1.0])
        jar = self.target.pose.sp.p
        task_yaw = 2 * np.arctan2(self.task_pose.q[3], self.task_pose.q[0])
        yaw = wrist_centred_yaw(task_yaw, jar, TWIST)
        down = (yaw_pose([0, 0, 0], yaw) * TOP_DOWN).q
        lid = self.lid.pose.sp.p
        yield Waypoint(sapien.Pose(lid + 0.17 * up, down), gripper=1.0, name="above_lid")
        yield Waypoint(sapien.Pose(lid + GRASP_ABOVE_CENTRE * up, down), gripper=0.0, ignore_collisions=True,
                       name="grasp_lid")
        yield Waypoint(sapien.Pose(lid + 0.17 * up, down), ignore_collisions=True, name="lift")
        yield Waypoint(sapien.Pose(jar + 0.125 * up, down), name="above_jar")
        yield Waypoint(sapien.Pose(jar + 0.064 * up, down), ignore_collisions=True, name="lower")
        yield Waypoint(sapien.Pose(jar + 0.064 * up, (yaw_pose([0, 0, 0], yaw + TWIST) * TOP_DOWN).q),
                       gripper=1.0, ignore_collisions=True, name="twist")
