"""place_cups — hang 1, 2 or 3 mugs by their handles on the spokes of a mug tree.

Variations (3, RLBench order): the number of mugs to hang, ``index + 1``.
Randomisation: mugs 0-2 are sampled on a 0.476 x 0.3135 m boundary centred at (-0.025, 0.22)
(yaw +-pi, centres at least 0.10 m apart); whole-task yaw in [-pi/2, pi/2].
Scene: a static mug tree at (0.03, -0.149), yaw 49 deg: a 0.15 m square base, a 0.32 m pole and
four 1.3 cm x 9.5 cm spokes slanted 20 deg up, at yaws 0, 90, 180, 270 deg (tree frame) and
heights 0.149, 0.210, 0.149, 0.210 m. Spoke 3 already carries a fourth mug, as in RLBench. The
mugs (6.6 cm across, 8.3 cm tall, 9.5 cm with the handle) have a handle loop with a 2.1 x 3.9 cm
hole.
Success: nothing grasped AND each of mugs 0..index overlaps one of the detectors of spokes 0-2,
a 7 mm-radius cylinder coaxial with the spoke over its length (RLBench's success_detector0..2):
the handle hangs on a spoke.
Expert (7 waypoints per mug, mug k onto spoke k, RLBench's, plus a final retreat): 13 cm above
the grasp, open; straight down around the body, TCP 1.2 cm below the rim, fingers across the
handle's plane, close (ignore_collisions); lift 20 cm (ignore_collisions); the mug upright with
its handle's hole on the spoke's axis 15 cm out beyond the hang point; 6 cm out
(ignore_collisions); at the hang point, 6.5 cm along the spoke, the spoke 1 cm under the handle's
top bar (ignore_collisions); 1 cm lower, open (ignore_collisions); after the last mug, 8 cm
straight up (ignore_collisions).

Grasp rule, in the mug's frame (its handle makes it asymmetric): the hand's yaw is the mug's
(``GRASP_YAW``; fingers closing along the mug's y, across the handle's plane, in one order), so the
hand is one pose in the mug's frame at the grasp (anchor: the mug, for the first three waypoints of
each mug) and, with the mug's pose in the hand as measured once held, one pose in the tree's frame
at the spoke (anchor ``mug_tree``, the last four and the retreat). The hand turns by the mug's
yaw to the hang yaw (up to pi). A placement whose waypoints the arm cannot reach within 0.15 rad
of its joint limits is re-drawn at reset (base class): ~5 % of first placements with two mugs,
~25 % with three, mostly a mug whose handle points the way that takes the wrist past its limit.

Port choices: RLBench attaches the mug after a partial close (0.6); here the pads close around
the body's flat faces, and every carried pose is computed from the mug's pose in the hand
(measured while held). The descent onto the mug is a straight line (``linear``): near the robot
a joint-space line bows enough for a finger to land on the rim. The approach starts 15 cm out
(RLBench ~11 cm): closer in, the planned path to it skims the tree, and the carried mug, lagging
its plan by ~1 cm, can catch a spoke. The final retreat (7k + 1 waypoints; RLBench 7k) lets the
last hung mug swing free of the open fingers, which it otherwise touches (NothingGrasped false).
A hung mug swings about its spoke until it hangs under it (its rotation damped, standing for the
handle's friction on the spoke); the spokes have friction 1.0 so it does not slide down the slant
to the pole. Spoke 3's mug starts where a hung mug comes to rest (measured once,
``HANGING_IN_SPOKE``). The spoke layout (yaws, which two are high) is ours: the spec gives only
the heights. The planner keeps 2.5 cm from obstacles (1 cm elsewhere): among hung mugs the arm,
lagging its path, otherwise met the tree or a mug; the reset's reachability check keeps 0.15 rad
from the joint limits. Remaining failures (7 of seeds 2000-2099): the straight descent onto a later
mug finds no continuous IK from where the previous mug left the arm (5), a third mug caught on
its neighbour (2).
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import AnyOf, ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.cups import MUG, MUG_TREE, build_mug, build_mug_tree
from polarnet_ms.sim.hand import TOP_DOWN, pose_in_hand
from polarnet_ms.sim.poses import about_y, raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

TREE_AT, TREE_YAW = (0.03, -0.149), np.deg2rad(49.0)
BOUNDARY = ((-0.025, 0.22), (0.238, 0.157))          # (centre, half size), task frame
MIN_DISTANCE = 0.10
MUG_FOOTPRINT = (0.0475, 0.033)    # half the 9.5 x 6.6 cm bounding box
DETECTOR_RADIUS = 0.007
HANG_ALONG = 0.065           # the handle's hole this far along the spoke from the pole
HANG_GAP = 0.01              # spoke top to the handle's top bar while sliding on
APPROACH, CLOSER, DROP = 0.15, 0.06, 0.01
RETREAT = 0.08              # straight up after the last release
GRASP_BELOW_RIM = 0.012
ABOVE, LIFT = 0.13, 0.20
PRELOADED = 3                # the spoke that already carries a mug
GRASP_YAW = (0.0, 0.0, 0.0)  # hand yaw minus the mug's at the grasp of mug k (0 or pi: across the handle's plane)
# Where a mug hung by the expert comes to rest, in its spoke's frame (MUG_TREE.spoke_pose):
# measured by letting mugs released at ``hang_pose`` swing out for 30 s on spokes 0 and 1.
HANGING_IN_SPOKE = sapien.Pose([-0.025, -0.030, -0.051], [0.397, -0.624, -0.237, -0.630])

ONE_MUG = ("place 1 cup on the cup holder", "pick up one cup and put it on the mug tree",
           "move 1 mug from the table to the cup holder",
           "pick up one cup and slide its handle onto a spoke on the mug holder")
SEVERAL_MUGS = ("place {count} cups on the cup holder", "pick up {count} cups and place them on the holder",
                "move {count} cups from the table to the mug tree",
                "pick up {count} mugs and slide their handles onto the cup holder spokes")


@register_task("place_cups")
class PlaceCups(RLBenchEnv):
    # RLBench's variation i places i + 1 mugs, one mug in its own words.
    variations = Variations.product(ONE_MUG, count=(1,)) + Variations.product(SEVERAL_MUGS, count=(2, 3))
    base_rotation_bounds = (-np.pi / 2, np.pi / 2)
    task_bounds = ((-0.27, 0.22), (-0.26, 0.38))
    feasibility_joint_margin = 0.15  # rad: the carried mugs' poses are predicted at reset
    planning_margin = 0.025          # m: with two mugs hung, the lagging arm met the tree or a mug at 1 cm

    def load_task(self):
        self.tree = build_mug_tree(self.scene)
        self.mugs = [build_mug(self.scene, f"mug{k}") for k in range(3)]
        self.hung_mug = build_mug(self.scene, f"mug{PRELOADED}")

    def graspable(self):
        return self.mugs

    def _tree_pose(self) -> sapien.Pose:
        return task_local(self.task_pose, (*TREE_AT, 0.0), TREE_YAW)

    def hang_pose(self, spoke: int, lowered: float = 0.0) -> sapien.Pose:
        """World pose of an upright mug with spoke ``spoke`` through its handle's hole at the hang
        point, ``HANG_GAP - lowered`` under its top bar; the body on the spoke's anticlockwise side."""
        tree = self._tree_pose()
        along = MUG_TREE.spoke_root(spoke) + HANG_ALONG * MUG_TREE.spoke_direction(spoke)
        axis_point = (tree * sapien.Pose(p=along)).p
        top_bar_underside = MUG.hole_z[1]
        hole = np.array([MUG.hole_centre[0], 0.0, top_bar_underside - MUG_TREE.spoke_radius - HANG_GAP + lowered])
        yaw = yaw_of(tree) + MUG_TREE.spoke_yaws[spoke] - np.pi / 2    # handle (+x) clockwise of the spoke
        mug = yaw_pose([0.0, 0.0, 0.0], yaw)
        return sapien.Pose(axis_point - mug.to_transformation_matrix()[:3, :3] @ hole, mug.q)

    def hanging_pose(self, spoke: int) -> sapien.Pose:
        """World pose of a mug at rest hanging from spoke ``spoke``."""
        return self._tree_pose() * MUG_TREE.spoke_pose(spoke) * HANGING_IN_SPOKE

    def init_episode(self, values, rng):
        self.count = values.count
        self.tree.set_pose(self._tree_pose())
        boundary = SpawnBoundary(*BOUNDARY)
        placed = [boundary.sample(rng, MUG_FOOTPRINT, min_distance=MIN_DISTANCE) for _ in self.mugs]
        for mug, (xy, yaw) in zip(self.mugs, placed):
            mug.set_pose(task_local(self.task_pose, (xy[0], xy[1], 0.0), yaw))
        self.hung_mug.set_pose(self.hanging_pose(PRELOADED))
        for mug in [*self.mugs, self.hung_mug]:
            mug.set_linear_velocity(np.zeros(3))
            mug.set_angular_velocity(np.zeros(3))
        tree = self._tree_pose()
        along_spoke = about_y(np.pi / 2)   # cylinder z -> spoke x
        detectors = [Volume(tree * MUG_TREE.spoke_pose(s) * along_spoke, radius=DETECTOR_RADIUS,
                            half_height=MUG_TREE.spoke_length / 2) for s in range(3)]
        hung = [AnyOf([DetectedIn(mug, d) for d in detectors]) for mug in self.mugs[: self.count]]
        return ConditionSet([NothingGrasped(self.agent, self.graspable()), *hung])

    def expert(self):
        tree = self.tree.name
        for k, mug in enumerate(self.mugs[: self.count]):
            pose = mug.pose.sp
            hang = self.hang_pose(k)
            # Fingers close across the handle's plane (along the mug's y), the hand turned
            # GRASP_YAW[k] from the mug: one grasp in the mug's frame, so one pose in the tree's
            # frame at the hang point.
            grasp_at = [*pose.p[:2], pose.p[2] + MUG.height - GRASP_BELOW_RIM]
            grasp = yaw_pose(grasp_at, yaw_of(pose) + GRASP_YAW[k]) * TOP_DOWN
            yield Waypoint(raised(grasp, ABOVE), gripper=1.0, name="above_mug", anchor=mug.name)
            yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, linear=True, name="grasp_mug", anchor=mug.name)
            yield Waypoint(raised(grasp, LIFT), ignore_collisions=True, name="lift", anchor=mug.name)
            out = (self._tree_pose() * sapien.Pose(p=MUG_TREE.spoke_direction(k))).p - self._tree_pose().p
            for name, distance, ignore in (("approach_spoke", APPROACH, False), ("closer", CLOSER, True),
                                           ("slide_on", 0.0, True)):
                target = sapien.Pose(hang.p + distance * out, hang.q) * pose_in_hand(self.agent, mug, grasp).inv()
                yield Waypoint(target, ignore_collisions=ignore, name=name, anchor=tree)
            lowered = self.hang_pose(k, lowered=DROP) * pose_in_hand(self.agent, mug, grasp).inv()
            yield Waypoint(lowered, gripper=1.0, ignore_collisions=True, name="release", anchor=tree)
        # Not in RLBench: the last hung mug swings against the open fingers unless the hand leaves.
        yield Waypoint(raised(lowered, RETREAT), ignore_collisions=True, name="retreat", anchor=tree)
