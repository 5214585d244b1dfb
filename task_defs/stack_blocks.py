"""stack_blocks — stack 2, 3 or 4 blocks of the named colour on a small platform.

Variations (60, RLBench order): colour ``COLORS[i // 3]`` x count ``2 + i % 3``.
Randomisation: four target-coloured and four distractor 5 cm cubes are sampled (yaw +-pi, at
least 0.1 m apart on the same plane) over four planes chosen by area: two 0.60 x 0.36 m planes
centred at task y = +-0.225 and two 0.25 x 0.10 m planes centred at x = +-0.175. The four
distractors share one colour drawn from the 19 others (RLBench indexes its two draws with
``int(i / 4)``, always 0). Whole-task yaw +-pi.
Scene: the eight dynamic cubes (0.125 kg) and a static light-green 7.5 x 7.5 x 5 cm platform at the
task centre.
Success: at least ``count`` target-coloured blocks touch a 1 x 1 cm column on the platform's axis
(from its centre, 2.5 cm up, to 20 cm above that) and nothing is grasped.
Expert, per block k = 0..count-1 (6 waypoints, the last skipped for the last block): 10 cm above
the block, gripper down along its faces; at the block, close (ignore_collisions); lift to 20 cm
above it (ignore_collisions); above the platform at 15.5 + 6k cm; 5 cm lower, open
(ignore_collisions); back up, 15 cm above the release (RLBench: 5 cm, the pose above the platform).

Port choices: the blocks are gripped between the finger pads' centres (our TCP), so RLBench's
tip heights are TCP heights here. RLBench re-chooses a plane on every sampling try; we choose one
by area and try it, re-choosing while its spot search fails.
Frames: each block's three poses are fixed in that block's frame (anchor ``stack_blocks_target<k>``),
chosen by the visible layout (:func:`grasp_yaw`): of its four face directions, the TCP's x axis
takes the one nearest the direction from the block to the platform. It switches by pi/2 where that
direction lies 45 deg from two faces (the cube's symmetry). The platform poses are fixed in the
platform's frame (``stack_blocks_target_plane``): of its four faces, the one nearest the hand's
grasp yaw (the block turns at most 45 deg in the hand's carry; the same switch, for the square
platform). An earlier rule then turned the grasp by pi into world yaws [-pi/2, pi/2), which flipped
between neighbouring scenes. The whole layout is symmetric under a half turn (and the task is
placed near yaw 0 or pi), so no rule in the task's own frame would be visible. With grasps all
round, the hand's turn from one block's release to the next grasp sometimes passes the wrist's
limit, so a straight move is impossible and the arm swings in joint space: the higher back-up
keeps that swing clear of the stack (the pose-only expert, unchecked: 24 of 25 with it, 21 without;
pointing the TCP's x away from the platform instead, 20 with it). Placements whose poses are out of
reach are re-drawn by the reset's reachability check.
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.blocks import build_cube
from polarnet_ms.sim.builders import build_box, set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedSeveral, NothingGrasped, sensor_box
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.poses import nearest_equivalent, raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.spawn import BoundaryError, SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

BLOCK_EDGE, BLOCK_MASS = 0.05, 0.125
N_TARGETS = N_DISTRACTORS = 4
PLATFORM_SIZE, PLATFORM_RGB = (0.075, 0.075, 0.05), (0.5, 1.0, 0.5)
PLANES = [((0.0, 0.225), (0.30, 0.18)), ((0.0, -0.225), (0.30, 0.18)),   # (centre, half size), task frame
          ((0.175, 0.0), (0.125, 0.05)), ((-0.175, 0.0), (0.125, 0.05))]
MIN_DISTANCE = 0.1
PLANE_TRIES = 40
COLUMN_EDGE, COLUMN_Z0, COLUMN_HEIGHT = 0.01, 0.025, 0.20
ABOVE, LIFT = 0.10, 0.20              # above the block before the grasp / after it
RELEASE_Z, LEVEL_STEP, DROP = 0.155, 0.06, 0.05  # RLBench: platform_z + 0.08 + 0.06 k + 0.05, then 5 cm lower
BACK_UP = 0.10                        # the hand backs up this much higher than it came (RLBench: 0)


TEMPLATES = ("stack {count} {colour} blocks", "place {count} of the {colour} cubes on top of each other",
             "pick up and set down {count} {colour} blocks on top of each other",
             "build a tall tower out of {count} {colour} cubes",
             "arrange {count} {colour} blocks in a vertical stack on the table top",
             "set {count} {colour} cubes on top of each other")


def grasp_yaw(block_yaw: float, towards_platform: float) -> float:
    """Yaw of a top-down grasp of a cube (``yaw_pose(p, yaw) * TOP_DOWN``: the TCP's x axis points
    along yaw, the fingers close across it, along a pair of faces' normals): of the cube's four face
    directions, the one nearest ``towards_platform``, the direction from the block to the platform
    (within 45 deg of it). The TCP's x axis then points at the platform and the hand's width (along
    the fingers) stays clear of the stack. The choice switches by pi/2 where that direction lies 45
    deg from both nearest faces (the cube's symmetry, unavoidable)."""
    return nearest_equivalent(block_yaw, towards_platform)


@register_task("stack_blocks")
class StackBlocks(RLBenchEnv):
    variations = Variations.product(TEMPLATES, colour=COLORS, count=(2, 3, 4))  # index 3 c + k: COLORS[c], 2 + k
    keeps_table_points = True
    task_bounds = ((-0.30, 0.30), (-0.405, 0.405))  # the four spawn planes

    def load_task(self):
        self.targets = [build_cube(self.scene, f"stack_blocks_target{k}", BLOCK_EDGE, COLORS[0][1], BLOCK_MASS)
                        for k in range(N_TARGETS)]
        self.distractors = [build_cube(self.scene, f"stack_blocks_distractor{k}", BLOCK_EDGE, COLORS[0][1],
                                       BLOCK_MASS) for k in range(N_DISTRACTORS)]
        self.platform = build_box(self.scene, "stack_blocks_target_plane", PLATFORM_SIZE, PLATFORM_RGB, body="static")

    def graspable(self):
        return self.targets + self.distractors

    def _sample_on_planes(self, planes: list[SpawnBoundary], rng) -> tuple[np.ndarray, float]:
        areas = np.array([b.half_size[0] * b.half_size[1] for b in planes])
        for _ in range(PLANE_TRIES):
            plane = planes[rng.choice(len(planes), p=areas / areas.sum())]
            try:
                return plane.sample(rng, (BLOCK_EDGE / 2, BLOCK_EDGE / 2), min_distance=MIN_DISTANCE)
            except BoundaryError:
                continue
        raise BoundaryError("no free spot on any stack_blocks plane")

    def init_episode(self, values, rng):
        colour, self.count = values.colour, values.count
        others = [i for i, c in enumerate(COLORS) if c != colour]  # the distractors' colour: any other
        distractor_colour = int(rng.choice(others))
        self.platform.set_pose(task_local(self.task_pose, (0.0, 0.0, PLATFORM_SIZE[2] / 2)))
        planes = [SpawnBoundary(centre=c, half_size=h) for c, h in PLANES]
        for block, rgb in zip(self.targets + self.distractors,
                              [colour.rgb] * N_TARGETS + [COLORS[distractor_colour].rgb] * N_DISTRACTORS):
            xy, yaw = self._sample_on_planes(planes, rng)
            block.set_pose(task_local(self.task_pose, (xy[0], xy[1], BLOCK_EDGE / 2), yaw))
            set_color(block, rgb)
        column = sensor_box(self.task_pose, (0.0, 0.0), (COLUMN_EDGE, COLUMN_EDGE), COLUMN_Z0, COLUMN_HEIGHT)
        return ConditionSet([DetectedSeveral(self.targets, column, self.count),
                             NothingGrasped(self.agent, self.graspable())])

    def expert(self):
        task_yaw = yaw_of(self.task_pose)
        platform = self.platform.name
        for k, block in enumerate(self.targets[: self.count]):
            pose = block.pose.sp
            to_platform = self.task_pose.p[:2] - pose.p[:2]
            hand_yaw = grasp_yaw(yaw_of(pose), float(np.arctan2(to_platform[1], to_platform[0])))
            grasp = yaw_pose(pose.p, hand_yaw) * TOP_DOWN
            yield Waypoint(raised(grasp, ABOVE), name="above_block", anchor=block.name)
            yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, name="grasp", anchor=block.name)
            yield Waypoint(raised(grasp, LIFT), ignore_collisions=True, name="lift", anchor=block.name)
            place_yaw = nearest_equivalent(task_yaw, hand_yaw)  # the block's faces along the platform's
            above = task_local(self.task_pose, (0.0, 0.0, RELEASE_Z + LEVEL_STEP * k),
                               place_yaw - task_yaw) * TOP_DOWN
            yield Waypoint(above, name="above_platform", anchor=platform)
            yield Waypoint(raised(above, -DROP), gripper=1.0, ignore_collisions=True, name="release",
                           anchor=platform)
            if k < self.count - 1:
                yield Waypoint(raised(above, BACK_UP), name="back_up", anchor=platform)
