"""stack_cups — stack the other two cups into the cup of the named colour.

Variations (20, RLBench order): the base cup (``cup2``) has RLBench colour ``index``.
Randomisation: the other two cups each get a colour drawn uniformly from the 19 other indices
(they may match each other); the cups are sampled on a 0.40 x 0.60 m boundary at the task
centre in the order cup2, cup1, cup3 (footprints apart, centres at least 0.05 m apart, no
rotation); whole-task yaw +-pi.
Scene: three dynamic 14 cm cups (~60 g), 9.4 cm across the rim: a conical body (5.6 cm across the
bottom), a ledge 11 cm up and a 3 cm vertical rim band. A cup dropped into another rests on its
ledge 3.3 cm higher with ~2 mm of radial clearance between the cones.
Success: cup1 and cup3 both overlap a 2 cm-radius cylinder on cup2's axis from 9 mm to 10.9 cm
above its bottom (RLBench's ``success`` sensor, a child of cup2), and nothing is grasped.
Expert (RLBench's 10 waypoints plus one), per cup (cup1, then cup3): 10 cm above the grasp, open;
pinch the rim band (one finger inside, TCP 9 mm below the rim), close; lift to 0.33 m
(ignore_collisions); above cup2 at 0.33 m; lower until the carried cup is 1 cm above its nesting
height (the top of the stack plus 3.3 cm), open (ignore_collisions); after the first cup only,
back up 10 cm (ignore_collisions).

Grasp rule (the cup looks the same from every side, so the rule is in the visible layout): the
pads pinch the band at the one of its 16 flat sectors whose hand footprint (a segment along the
closing axis) stays farthest from cup2 and from the cups still to be moved, the hand's closing
axis (TCP y) radial and pointing in toward the cup's axis (one finger order in every scene); the
cup is carried without turning, so the poses over and into cup2 keep the grasp's orientation and
follow the cup's bottom as measured in the hand. Anchors: the grasped cup for the first three
waypoints of each cup, ``cup2`` for the rest. A placement whose waypoints the arm cannot reach
(the wrist past its limit for the grasp the rule picks) is re-drawn at reset by the base class.
The moves down to the rim, up, down into cup2 and back up are straight lines (``linear``); the
carry over cup2 is checked at reset (the cup not yet held) as the straight line the evaluator
tries first and planned in joint space once the cup is held. Planned in joint space, a move that
needed another IK branch swung the arm round and shook the cup loose or knocked cup2 over.

Port choices: the back-up waypoint (11 waypoints; RLBench 10) lifts the open fingers out of the
stack before the next move, which otherwise may start from fingers still touching the band and
drag the stack over. RLBench attaches the cup at its rim 4 cm from the axis; here the pads pinch
the band at one of its 16 flat sectors, chosen as above (RLBench's offsets are fixed). RLBench
releases the cup ~8 cm above cup2's bottom whatever the stack; ours releases it 1 cm above its
resting height on the current stack top. The cups collide as real cups (rings of boxes; RLBench's
physical body is a 6 cm disc).
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.cups import CUP, build_cup
from polarnet_ms.sim.hand import TOP_DOWN, grasping, hand_and_object
from polarnet_ms.sim.poses import raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

BOUNDARY = ((0.0, 0.0), (0.20, 0.30))    # (centre, half size), task frame
MIN_DISTANCE = 0.05
SENSOR_RADIUS, SENSOR_FROM, SENSOR_LENGTH = 0.02, 0.009, 0.10   # on cup2's axis, from its bottom
GRASP_BELOW_RIM = 0.009                  # TCP below the rim: the pads span 0.3-1.8 cm below it
ABOVE, CARRY_Z, RELEASE_GAP = 0.10, 0.33, 0.01
BACK_UP = 0.10                           # straight up from the first release, clear of the stack
# The hand's footprint along its closing axis, from the cup's axis outward through the grasp
# point (m): the hand body reaches 10 cm either side of the TCP, the outer pad 5.5 cm out.
HAND_REACH = (CUP.band_mid_radius - 0.10, CUP.band_mid_radius + 0.10)
STACKING_ORDER = ("cup1", "cup3")        # into cup2, RLBench's order
STACKED_WITHIN = 0.01                    # a cup this close to cup2's axis (xy) counts as stacked


def segment_distance(point, a, b) -> float:
    """Distance (xy) from ``point`` to the segment a-b."""
    ab, ap = b - a, point - a
    t = np.clip(ap @ ab / (ab @ ab), 0.0, 1.0)
    return float(np.linalg.norm(ap - t * ab))

TEMPLATES = ("stack the other cups on top of the {colour} cup", "place two of the cups onto the odd cup out",
             "put the remaining two cups on top of the {colour} cup",
             "pick up and set the cups down into the {colour} cup",
             "create a stack of cups with the {colour} cup as its base",
             "keeping the {colour} cup on the table, stack the other two onto it")


@register_task("stack_cups")
class StackCups(RLBenchEnv):
    variations = Variations.product(TEMPLATES, colour=COLORS)
    task_bounds = ((-0.20, 0.20), (-0.30, 0.30))

    def load_task(self):
        # RLBench's names: cup2 is the base; cup1 then cup3 go into it.
        self.cups = {name: build_cup(self.scene, name, COLORS[0][1]) for name in ("cup1", "cup2", "cup3")}

    def graspable(self):
        return [self.cups["cup1"], self.cups["cup2"], self.cups["cup3"]]  # holding any cup blocks success

    def init_episode(self, values, rng):
        others = [k for k, c in enumerate(COLORS) if c != values.colour]
        set_color(self.cups["cup2"], values.colour.rgb)
        for name in ("cup1", "cup3"):
            set_color(self.cups[name], COLORS[int(rng.choice(others))][1])
        boundary = SpawnBoundary(*BOUNDARY)
        for name in ("cup2", "cup1", "cup3"):
            xy, _ = boundary.sample(rng, (CUP.rim_radius, CUP.rim_radius), yaw_range=(0.0, 0.0),
                                    min_distance=MIN_DISTANCE)
            cup = self.cups[name]
            cup.set_pose(task_local(self.task_pose, (xy[0], xy[1], 0.0)))
            cup.set_linear_velocity(np.zeros(3))
            cup.set_angular_velocity(np.zeros(3))
        sensor = Volume(sapien.Pose(p=[0.0, 0.0, SENSOR_FROM + SENSOR_LENGTH / 2]), radius=SENSOR_RADIUS,
                        half_height=SENSOR_LENGTH / 2, link=self.cups["cup2"])
        return ConditionSet([DetectedIn(self.cups["cup1"], sensor), DetectedIn(self.cups["cup3"], sensor),
                             NothingGrasped(self.agent, self.graspable())])

    def _grasp(self, cup) -> sapien.Pose:
        """TCP pose pinching ``cup``'s band at the flat sector whose hand footprint (a segment
        along the closing axis) stays farthest from cup2 and the cups still to be moved after it
        (an earlier one is in cup2 by then), so the reset's reachability check sees the same grasp."""
        pose = cup.pose.sp
        name = next(n for n, c in self.cups.items() if c is cup)
        later = list(STACKING_ORDER[STACKING_ORDER.index(name) + 1:])
        others = [self.cups[name].pose.sp.p[:2] for name in ["cup2", *later]]
        best, best_clearance = None, -np.inf
        for k in range(CUP.sectors):
            azimuth = yaw_of(pose) + CUP.sector_angle(k)
            out = np.array([np.cos(azimuth), np.sin(azimuth)])
            a, b = pose.p[:2] + HAND_REACH[0] * out, pose.p[:2] + HAND_REACH[1] * out
            clearance = min(segment_distance(p, a, b) for p in others)
            if clearance > best_clearance:
                best, best_clearance = azimuth, clearance
        point = pose.p + np.array([*(CUP.band_mid_radius * np.array([np.cos(best), np.sin(best)])),
                                   CUP.height - GRASP_BELOW_RIM])
        # The hand's closing axis (TCP y) radial, pointing in toward the cup's axis: one finger order.
        return yaw_pose(point, best - np.pi / 2) * TOP_DOWN

    def _bottom_from_tcp(self, cup, grasp: sapien.Pose) -> np.ndarray:
        """World vector from the TCP to ``cup``'s bottom centre: measured while it is held, else
        as the planned ``grasp`` would hold it."""
        tcp, pose = hand_and_object(self.agent, cup, grasp)
        return pose.p - tcp.p

    def _stack_top(self, carried) -> np.ndarray:
        """Bottom centre of the highest cup other than ``carried`` standing in cup2 (cup2 itself
        when none is)."""
        base = self.cups["cup2"].pose.sp.p
        stacked = [p for p in (c.pose.sp.p for c in self.graspable() if c is not carried)
                   if np.linalg.norm(p[:2] - base[:2]) < STACKED_WITHIN and p[2] > base[2]]
        return max(stacked, key=lambda p: p[2], default=base)

    def expert(self):
        last = self.cups[STACKING_ORDER[-1]]
        base = self.cups["cup2"].name
        for name in STACKING_ORDER:
            cup = self.cups[name]
            grasp = self._grasp(cup)
            yield Waypoint(raised(grasp, ABOVE), gripper=1.0, name="above_cup", anchor=cup.name)
            yield Waypoint(grasp, gripper=0.0, linear=True, name="grasp_rim", anchor=cup.name)
            # Straight up and down; the carry over cup2 is checked at reset (the cup not yet held) as
            # the straight line the evaluator tries first, and planned in joint space once held.
            checking = not grasping(self.agent, cup)
            lift = sapien.Pose([*grasp.p[:2], self.task_pose.p[2] + CARRY_Z], grasp.q)
            yield Waypoint(lift, ignore_collisions=True, linear=True, name="lift", anchor=cup.name)
            offset = self._bottom_from_tcp(cup, grasp)
            top = self._stack_top(cup)
            above = sapien.Pose([*(top[:2] - offset[:2]), lift.p[2]], grasp.q)
            yield Waypoint(above, linear=checking, name="above_base", anchor=base)
            offset = self._bottom_from_tcp(cup, grasp)
            target = self._stack_top(cup) + np.array([0.0, 0.0, CUP.nest_step + RELEASE_GAP])
            release = sapien.Pose(target - offset, grasp.q)
            yield Waypoint(release, gripper=1.0, ignore_collisions=True, linear=True, name="release", anchor=base)
            if cup is not last:
                yield Waypoint(raised(release, BACK_UP), ignore_collisions=True, linear=True, name="back_up",
                               anchor=base)
