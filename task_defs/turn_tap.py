"""turn_tap — grasp the left or right handle of a tap and turn it.

Variations (2, RLBench order): 0 left, 1 right.
Randomisation: none inside the task; whole-task yaw +-pi.
Scene (RLBench's model is unavailable; this is our design): a chrome faucet on a 0.08 x 0.30 m
base plate — a 17 cm column with its spout toward the task's -x — and two lever handles on
revolute joints about z, on posts at y = +0.11 m (left) and -0.11 m (right). Each lever is a
10 cm bar, 1.8 cm wide, centred 13.7 cm above the table on its joint axis; the left handle turns
0 -> 2.1 rad anticlockwise seen from above, the right one 0 -> -2.1 rad.
Success: the chosen handle's joint moved more than 1.57 rad (RLBench ``JointCondition``).
Expert (2 waypoints, RLBench's waypoint0/1), both rigid in the tap's frame (anchor ``tap``), as
RLBench's waypoint dummies are children of the tap: top-down at the lever's axis with the fingers
across the bar (TCP 14.2 cm above the table, inside RLBench's keyframe band of 13-15 cm), close; the
same position turned 105 deg about the lever's axis (anticlockwise for left, clockwise for right;
ignore_collisions, as the planner would otherwise see the fingers cut through the lever at its
unturned pose). The lever looks the same turned by pi about its axis, so of the two grasps (the hand
flipped by pi about its approach axis) the expert always takes the one with the hand's +x (the
wrist camera's side) toward the spout, whatever the tap's yaw. Both moves are straight Cartesian
lines (``linear``): the grasp from the start pose, so the scripted expert and an evaluator that
tries straight lines first reach it in the same arm configuration, the one the reset checked (a
joint-space move may end in the other wrist branch, with joint 7 at its other limit, from which the
turn is out of reach); the turn, so the hand sweeps the 105 deg the short way. A placement whose
grasp line or turn line has no continuous IK is re-drawn (about 4 in 10 of the yaws: the wrist's
last joint has 332 deg of travel and the turn uses 105 of them). RLBench's extension strings for
this task are unknown.
"""

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import JointMoved
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.kitchen import Tap, build_tap
from polarnet_ms.sim.poses import about_z
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("left", "right")  # the tap's handles (joints) 0, 1
TEMPLATES = ("turn {side} tap", "rotate the {side} tap", "grasp the {side} tap and turn it")
TURN = (np.deg2rad(105), -np.deg2rad(105))   # hand rotation about the tap's z per side (rad)
# The hand's yaw in the tap frame at the grasp: TOP_DOWN's tool x is the frame's -x, i.e. the hand's
# x axis points toward the spout and the fingers close along the tap's y, across the lever's bar.
GRASP_YAW = 0.0


@register_task("turn_tap")
class TurnTap(RLBenchEnv):
    variations = Variations.product(TEMPLATES, side=OPTIONS)
    task_bounds = ((-0.125, 0.05), (-0.165, 0.165))  # the tap and the levers' sweep

    def load_task(self):
        self.tap = build_tap(self.scene)

    def init_episode(self, values, rng):
        self.side = OPTIONS.index(values.side)  # the handle's joint
        self.tap.articulation.set_root_pose(self.task_pose)
        self.tap.articulation.set_qpos(np.zeros(2))
        return JointMoved(self.tap.articulation, self.side, 1.57)

    def expert(self):
        side, turn = self.side, TURN[self.side]
        tap = self.tap.articulation.pose.sp
        axis = [0.0, Tap.SIDE_Y[side], Tap.grasp_height]             # on the lever's joint axis, tap frame
        grasp = about_z(GRASP_YAW, axis) * TOP_DOWN
        turned = about_z(turn, axis) * about_z(GRASP_YAW) * TOP_DOWN
        yield Waypoint(tap * grasp, gripper=0.0, linear=True, name="grasp", anchor="tap")
        yield Waypoint(tap * turned, ignore_collisions=True, linear=True, name="turn", anchor="tap")
