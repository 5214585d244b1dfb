"""slide_block_to_color_target — push a red block onto one of four coloured squares.

Variations (4, RLBench order): 0 green, 1 blue, 2 pink, 3 yellow (the target square).
Randomisation: none inside the task (fixed layout); whole-task yaw +-pi.
Scene: a dynamic red 5.625 cm cube (0.356 kg) at task (0.025, -0.025); four flat 0.10 x 0.10 m
squares with no collision, coloured as in RLBench's model: green (0.025, 0.150), blue
(0.225, 0.075), pink (0.025, -0.300), yellow (-0.219, -0.129).
Success: some part of the block inside the target's sensor box (0.10 x 0.10 m, table up 0.10 m).
Expert: RLBench's path for the target, gripper pointing down and half closed
(``close_gripper(0.5)`` at the first waypoint), fingertips at block-centre height (2.7 cm) and
0.8 cm for each path's last push; every move after the first ignores collisions. Green and pink:
behind the block, then one push (2 waypoints). Blue and yellow: push along the task's x, back
off 10 cm, go round, push along y (5 waypoints).

Port choices: heights are fingertip heights (our TCP sits 9.5 mm above the fingertips); the two
fingers are spread across each push direction so both touch the block's face; every move after the
first is a straight Cartesian line (RLBench plans them in joint space with no obstacles, which for
these short moves is close to a straight line; ours must not dip the fingertips, 8 mm up, into the
table).

Frames: every pose is fixed in the task's layout, the frame of the target square (anchor
``target<v+1>``): the hand's yaw (of ``yaw_pose(p, yaw) * TOP_DOWN``) is each push's own direction
in the task frame, of the two equivalent finger spreads always that one (an earlier rule chose by
the world yaw and flipped between neighbouring placements). The hand then turns +90 deg between the
two pushes of blue and yellow; in placements where that turn would take the wrist joint past its
limit no straight line exists, and the reset's reachability check, which keeps 0.15 rad from the
joint limits, re-draws the placement (seeds 0-29: 20 % of blue placements re-drawn, 10 % of green's,
footprint re-draws included).
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.blocks import build_cube, build_square
from polarnet_ms.sim.conditions import DetectedIn, sensor_box
from polarnet_ms.sim.hand import FINGERTIP_BEYOND_TCP, TOP_DOWN
from polarnet_ms.sim.poses import task_local
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

BLOCK_EDGE, BLOCK_MASS, BLOCK_XY = 0.05625, 0.356, (0.025, -0.025)
TARGET_EDGE = 0.10
SENSOR_HEIGHT = 0.10
# (name, RGB of RLBench's model, task (x, y)) in variation order
TARGETS = [("green", (0.0, 0.68, 0.0), (0.025, 0.150)),
           ("blue", (0.0, 0.0, 0.85), (0.225, 0.075)),
           ("pink", (1.0, 0.08, 0.57), (0.025, -0.300)),
           ("yellow", (1.0, 0.76, 0.0), (-0.219, -0.129))]
PUSH_Z, FINAL_PUSH_Z = 0.027, 0.008  # fingertip heights above the table
# Per variation: task (x, y) of each waypoint; the first is behind the block, the last a final push.
PATHS = [
    [(0.028, -0.102), (0.028, 0.145)],
    [(-0.072, -0.027), (0.178, -0.027), (0.078, -0.027), (0.221, -0.154), (0.225, 0.070)],
    [(0.022, 0.052), (0.022, -0.295)],
    [(0.078, -0.027), (-0.172, -0.027), (-0.072, -0.027), (-0.215, 0.100), (-0.219, -0.124)],
]
# The segments that push (waypoint index k pushes from k-1 to k); the others only move the hand.
PUSH_ENDS = [(1,), (1, 4), (1,), (1, 4)]


def push_yaw(path, end: int) -> float:
    """Task-frame direction (rad) of the push that ends at waypoint ``end``."""
    (x0, y0), (x1, y1) = path[end - 1], path[end]
    return float(np.arctan2(y1 - y0, x1 - x0))

TEMPLATES = ("slide the block to {colour} target", "slide the block onto the {colour} square",
             "push the block until it is sitting on top of the {colour} target",
             "slide the block towards the {colour} plane",
             "cover the {colour} target with the block by pushing the block in its direction")


@register_task("slide_block_to_color_target")
class SlideBlockToColorTarget(RLBenchEnv):
    variations = Variations.product(TEMPLATES, colour=[name for name, _, _ in TARGETS])
    keeps_table_points = True
    task_bounds = ((-0.27, 0.28), (-0.35, 0.20))  # the four squares and the yellow path
    feasibility_joint_margin = 0.15  # rad: a push that starts with the wrist at its limit has no straight path

    def load_task(self):
        self.block = build_cube(self.scene, "block", BLOCK_EDGE, (1.0, 0.0, 0.0), BLOCK_MASS)
        self.squares = [build_square(self.scene, f"target{i + 1}", (TARGET_EDGE, TARGET_EDGE), rgb)
                        for i, (_, rgb, _) in enumerate(TARGETS)]

    def init_episode(self, values, rng):
        self.target = [name for name, _, _ in TARGETS].index(values.colour)  # into TARGETS, PATHS, self.squares
        self.block.set_pose(task_local(self.task_pose, (*BLOCK_XY, BLOCK_EDGE / 2)))
        for square, (_, _, xy) in zip(self.squares, TARGETS):
            square.set_pose(task_local(self.task_pose, (*xy, 0.0)))
        target_xy = TARGETS[self.target][2]
        return DetectedIn(self.block, sensor_box(self.task_pose, target_xy, (TARGET_EDGE, TARGET_EDGE),
                                                 0.0, SENSOR_HEIGHT))

    def _hand(self, xy, tip_z: float, push_direction: float) -> sapien.Pose:
        """TCP pose with the fingertips at task (x, y, tip_z), pointing down, fingers spread
        across ``push_direction`` (task-frame rad; TOP_DOWN spreads them along the yaw's +90 deg)."""
        return task_local(self.task_pose, (*xy, tip_z + FINGERTIP_BEYOND_TCP), push_direction) * TOP_DOWN

    def expert(self):
        path, pushes = PATHS[self.target], PUSH_ENDS[self.target]
        # Finger spread: a push's own direction at its start and end; a back-off keeps the last one.
        directions = []
        for k in range(len(path)):
            end = k if k in pushes else k + 1 if k + 1 in pushes else None
            directions.append(push_yaw(path, end) if end is not None else directions[-1])
        target = self.squares[self.target].name  # the path is fixed in the layout, as the target square
        for k, xy in enumerate(path):
            last = k == len(path) - 1
            pose = self._hand(xy, FINAL_PUSH_Z if last else PUSH_Z, directions[k])
            if k == 0:
                yield Waypoint(pose, gripper=0.5, name="behind_block", anchor=target)
            else:
                yield Waypoint(pose, ignore_collisions=True, linear=True,
                               name="push" if k in pushes else "reposition", anchor=target)
