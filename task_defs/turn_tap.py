"""turn_tap — grasp the left or right handle of a tap and turn it.

Variations (2, RLBench order): 0 left, 1 right.
Randomisation: none inside the task; whole-task yaw +-pi.
Scene (RLBench's model is unavailable; this is our design): a chrome faucet on a 0.08 x 0.30 m
base plate — a 17 cm column with its spout toward the task's -x — and two lever handles on
revolute joints about z, on posts at y = +0.11 m (left) and -0.11 m (right). Each lever is a
10 cm bar, 1.8 cm wide, centred 13.7 cm above the table on its joint axis; the left handle turns
0 -> 2.1 rad anticlockwise seen from above, the right one 0 -> -2.1 rad.
Success: the chosen handle's joint moved more than 1.57 rad (RLBench ``JointCondition``).
Expert (2 waypoints, RLBench's waypoint0/1): top-down at the lever's axis with the fingers across
the bar (TCP 14.2 cm above the table, inside RLBench's keyframe band of 13-15 cm), close; the same
position turned 105 deg about the vertical (anticlockwise for left, clockwise for right;
ignore_collisions, as the planner would otherwise see the fingers cut through the lever at its
unturned pose). Of the two equivalent grasps (the hand flipped by pi about its approach axis)
the expert takes the one that centres the wrist joint over the turn. RLBench's extension strings
for this task are unknown.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import JointMoved
from polarnet_ms.sim.kitchen import Tap, build_tap
from polarnet_ms.sim.poses import wrist_centred_yaw, yaw_pose
from polarnet_ms.sim.waypoints import TOP_DOWN, Waypoint

OPTIONS = ("left", "right")
TURN = (np.deg2rad(105), -np.deg2rad(105))   # hand rotation about world z per side (rad)


@register_task("TurnTap-v1")
class TurnTap(RLBenchEnv):
    task_name = "turn_tap"
    variation_count = 2
    task_bounds = ((-0.125, 0.05), (-0.165, 0.165))  # the tap and the levers' sweep

    def load_task(self):
        self.tap = build_tap(self.scene)

    @classmethod
    def instructions(cls, variation):
        option = OPTIONS[variation]
        return [f"turn {option} tap", f"rotate the {option} tap", f"grasp the {option} tap and turn it"]

    def init_episode(self, variation, rng):
        self.tap.articulation.set_root_pose(self.task_pose)
        self.tap.articulation.set_qpos(np.zeros(2))
        return JointMoved(self.tap.articulation, variation, 1.57)

    def expert(self):
        side, turn = self.variation, TURN[self.variation]
        grasp = self.tap.axis(side) + [0.0, 0.0, Tap.grasp_height - Tap.AXIS_TOP]
        # TOP_DOWN's tool x is world -x: at yaw psi the fingers close across a bar of yaw psi (mod pi).
        yaw = wrist_centred_yaw(self.tap.bar_yaw(side), grasp, turn)
        yield Waypoint(sapien.Pose(grasp, (yaw_pose([0, 0, 0], yaw) * TOP_DOWN).q), gripper=0.0, name="grasp")
        yield Waypoint(sapien.Pose(grasp, (yaw_pose([0, 0, 0], yaw + turn) * TOP_DOWN).q), ignore_collisions=True,
                       name="turn")
