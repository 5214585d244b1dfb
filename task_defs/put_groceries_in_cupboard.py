"""put_groceries_in_cupboard — put the named grocery item on the cupboard's bottom shelf.

Variations (9, RLBench order): the item, ``GROCERY_NAMES[i]`` = crackers, chocolate jello,
strawberry jello, soup, tuna, spam, coffee, mustard, sugar.
Randomisation: all nine items are sampled on one boundary in front of the cupboard (task x
-0.26 .. -0.03, y -0.36 .. 0.36; yaw +-pi, centres at least 0.1 m apart, footprints apart; a
fresh boundary when one fills up), the target first; a taller item is re-sampled where it would
stand under the hand's body over the target (the expert's finger line, 1 cm margin).
Whole-task yaw in [-1, 1] rad.
Scene (RLBench's model is unavailable; this is our design): nine dynamic items standing upright,
each at most 7 cm across the axis the fingers close on: boxes of crackers (12 x 5 x 14 cm),
chocolate jello (8.5 x 3.5 x 7), strawberry jello (7.5 x 3 x 6), spam (9.5 x 5 x 8.5) and sugar
(9 x 4 x 13.5); cans of soup (6.4 cm wide, 9.5 tall), tuna (6.4, 3.4) and coffee (6.8, 12); a
mustard bottle (8.5 x 5 x 12 with a cap). An open-fronted cupboard on legs, its front facing the
task's -x at x 0.08: 0.26 m deep, 0.46 m wide, its bottom shelf (the floor) 0.30 m above the
table and 0.46 m of headroom under its roof (top 0.775 m); the roof and the sides stand 5 cm
behind the shelf's front edge (flush with it, the roof touched the Panda's hand at its start pose in
every placement the workspace allows, and the first planned move then ignored it). RLBench's keyframes rise to 0.64 m
above the table, so its cupboard is elevated; ours has the headroom for the hand, wrist and
forearm above an item set on the shelf (the wrist rises 0.30 m above the TCP). Its back is open
above a 4 cm rail, so the front camera, behind it, sees through to the robot.
Success: nothing grasped AND the item overlaps the ``success`` box on the bottom shelf (the
interior's floor area, 0.10 m tall).
Expert (5 waypoints; RLBench's are unknown beyond wp1 being the item's grasp point): 10 cm above
the item's grasp point, open; top-down at the grasp point (2 cm under the top, half way up
short items), straight down (linear), close (ignore_collisions); lift to 5 cm above the entry height
(ignore_collisions);
the item's bottom 1.5 cm above the shelf 12 cm in front of the cupboard; straight in to 8 cm
behind the front (linear, ignore_collisions), open. The first three are rigid in the item's frame
(anchor: the item), the last two in the cupboard's (anchor ``cupboard``): there the hand's yaw is
the task's (fingers closing along the cupboard's width) and the TCP follows from the item's pose
in the hand, measured once held. Grasp rule, in the item's visible geometry: a box (or the
bottle) is gripped across its thin side, of the two grasps on that finger line (the item looks
the same turned by pi) the one that turns the hand least (at most pi/2) to its pose in the
cupboard; a can, the same from every side, with the fingers already along the cupboard's width
(no turn). A placement whose waypoints the arm cannot reach within 0.15 rad of its joint limits
(the straight descent starts where a planned path left the arm) is re-drawn at reset by the base
class: mostly a grasp that would put the wrist near its limit (~20 % of first placements).
Deviations: RLBench samples the items over its whole workspace; ours lie on the table in front
of the cupboard (a spot under or behind it could not be reached). The sizes and colours are ours.
RLBench attaches a grasped item; here the pads hold it by friction. Our highest keyframe (the
lift, 0.33-0.49 m above the table) stays below RLBench's 0.64 m: a higher shelf would need more
headroom above it than a cupboard on a table plausibly has, and the arm cannot reach top-down
much above 0.5 m at the cupboard's distance (the items go 8 cm behind the front: reachable for 3
of 4 sampled placements, 1 of 4 at 11 cm). With the items only 0.1 m apart, the hand's 21 cm
wide body landed on a taller neighbour on the target's finger line in ~8 % of episodes (RLBench's
attached grasp ignores such collisions), hence the spawn rule keeping that spot free.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, sensor_box
from polarnet_ms.sim.hand import TOP_DOWN, pose_in_hand
from polarnet_ms.sim.poses import raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.shelves import CUPBOARD, GROCERIES, build_cupboard, build_grocery
from polarnet_ms.sim.spawn import BoundaryError, SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

GROCERY_NAMES = tuple(GROCERIES)
TEMPLATES = ("put the {item} in the cupboard", "pick up the {item} and place it in the cupboard",
             "move the {item} to the bottom shelf", "put away the {item} in the cupboard")
SPAWN_CENTRE, SPAWN_HALF = (-0.145, 0.0), (0.115, 0.36)
MIN_DISTANCE = 0.1
SPAWN_TRIES = 20                   # fresh boundaries before giving up (RLBench retries the episode)
SENSOR_HEIGHT = 0.10
ABOVE, LIFT = 0.10, 0.05           # pre-grasp height over the grasp point; lift over the entry height
ENTRY_GAP = 0.015                  # item bottom over the shelf while it goes in
BEFORE_FRONT, BEHIND_FRONT = 0.12, 0.08
# The Panda hand's body above a top-down TCP: half extents along the finger line and across it,
# and its bottom's height over the TCP.
HAND_HALF_ALONG, HAND_HALF_ACROSS, HAND_BOTTOM = 0.104, 0.032, 0.038
HAND_MARGIN = 0.01                 # spawn: taller items keep this clear of the hand over the target


def half_turn(angle: float) -> float:
    """``angle`` wrapped into [-pi/2, pi/2): the smallest turn that gives the same finger line."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def hand_clearance(yaw: float, grasp, others) -> float:
    """Smallest gap (m) between the hand's body, top-down at ``grasp`` (3,) turned ``yaw`` (its
    fingers close along yaw + pi/2), and the items in ``others`` [(bottom (3,), GroceryShape)]
    that reach above the body's bottom; negative for an overlap (footprints as circles)."""
    along = np.array([-np.sin(yaw), np.cos(yaw)])
    gap = np.inf
    for bottom, shape in others:
        if bottom[2] + shape.size[2] <= grasp[2] + HAND_BOTTOM:
            continue
        d = bottom[:2] - grasp[:2]
        reach = np.hypot(*shape.half_xy)
        gap = min(gap, max(abs(d @ along) - HAND_HALF_ALONG, abs(d[0] * along[1] - d[1] * along[0]) - HAND_HALF_ACROSS)
                  - reach)
    return float(gap)


def hand_line_yaw(item_yaw: float, shape) -> float:
    """Task-frame yaw, modulo pi, of the top-down hand grasping an item of task-frame yaw
    ``item_yaw`` (its fingers close along yaw + pi/2): across a box's (or the bottle's) y; along
    the cupboard's width for a can, which looks the same from every side."""
    return 0.0 if shape.kind == "can" else float(item_yaw)


@register_task("put_groceries_in_cupboard")
class PutGroceriesInCupboard(RLBenchEnv):
    variations = Variations.product(TEMPLATES, item=GROCERY_NAMES)
    base_rotation_bounds = (-1.0, 1.0)
    feasibility_joint_margin = 0.15  # rad: the straight grasp descent starts where a planned path left the arm
    task_bounds = ((SPAWN_CENTRE[0] - SPAWN_HALF[0], CUPBOARD.back_x), (-SPAWN_HALF[1], SPAWN_HALF[1]))

    def load_task(self):
        self.items = [build_grocery(self.scene, name) for name in GROCERY_NAMES]
        self.cupboard = build_cupboard(self.scene)

    def init_episode(self, values, rng):
        self.target = GROCERY_NAMES.index(values.item)  # into GROCERY_NAMES and self.items
        self.cupboard.set_pose(self.task_pose)
        for xy, yaw, item in zip(*self._spawn(rng, self.target), self.items):
            item.set_pose(task_local(self.task_pose, (xy[0], xy[1], 0.0), yaw))
            item.set_linear_velocity(np.zeros(3))
            item.set_angular_velocity(np.zeros(3))
        c = CUPBOARD
        inside = ((c.front_x + c.back_x - c.board) / 2, 0.0)
        sensor = sensor_box(self.task_pose, inside, (c.depth - c.board, 2 * (c.half_width - c.board)), c.shelf_z,
                            SENSOR_HEIGHT)
        return ConditionSet([NothingGrasped(self.agent, self.graspable()),
                             DetectedIn(self.items[self.target], sensor)])

    def _spawn(self, rng, chosen: int):
        """(centres (9, 2), yaws (9,)) in the task frame, from a fresh boundary until all nine fit.
        The target is placed first; a taller item may not stand where the hand's body will come
        down over the target (fingers across its y)."""
        order = [chosen] + [k for k in range(len(GROCERY_NAMES)) if k != chosen]
        target = GROCERIES[GROCERY_NAMES[chosen]]
        for _ in range(SPAWN_TRIES):
            boundary = SpawnBoundary(centre=SPAWN_CENTRE, half_size=SPAWN_HALF)
            spots = {}
            try:
                for k in order:
                    spots[k] = self._sample_clear(boundary, rng, GROCERIES[GROCERY_NAMES[k]],
                                                  None if k == chosen else (spots[chosen], target))
            except BoundaryError:
                continue
            return [spots[k][0] for k in range(len(order))], [spots[k][1] for k in range(len(order))]
        raise BoundaryError("the nine groceries do not fit their boundary")

    @staticmethod
    def _sample_clear(boundary, rng, shape, target):
        """A spot for ``shape`` on ``boundary``, clear of the hand over ``target`` ((xy, yaw), shape) if given."""
        for _ in range(SPAWN_TRIES):
            xy, yaw = boundary.sample(rng, shape.half_xy, min_distance=MIN_DISTANCE)
            if target is None:
                return xy, yaw
            (txy, tyaw), tshape = target
            grasp = np.array([*txy, tshape.grasp_height])
            if hand_clearance(hand_line_yaw(tyaw, tshape), grasp, [(np.array([*xy, 0.0]), shape)]) > HAND_MARGIN:
                return xy, yaw
            boundary.placed.pop()
        raise BoundaryError("no spot clear of the hand")

    def graspable(self):
        return list(self.items)

    def expert(self):
        item, shape = self.items[self.target], GROCERIES[self.values.item]
        name = item.name
        bottom = item.pose.sp.p
        task_yaw = yaw_of(self.task_pose)
        # In the cupboard the hand's yaw is the task's (fingers along the cupboard's width): one
        # pose in its frame. Of the two top-down grasps on the item's finger line (the item looks
        # the same turned by pi), the one that reaches it with the smaller turn (<= pi/2).
        line = task_yaw + hand_line_yaw(yaw_of(item.pose.sp) - task_yaw, shape)
        grasp_yaw = task_yaw - half_turn(task_yaw - line)
        down, placed = (yaw_pose([0, 0, 0], grasp_yaw) * TOP_DOWN).q, (yaw_pose([0, 0, 0], task_yaw) * TOP_DOWN).q
        grasp = sapien.Pose(bottom + [0.0, 0.0, shape.grasp_height], down)
        yield Waypoint(raised(grasp, ABOVE), gripper=1.0, name="above_item", anchor=name)
        yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, linear=True, name="grasp", anchor=name)
        entry_z = self.task_pose.p[2] + CUPBOARD.shelf_z + ENTRY_GAP + shape.grasp_height
        yield Waypoint(raised(grasp, entry_z + LIFT - grasp.p[2]), ignore_collisions=True, name="lift", anchor=name)
        # The item's bottom ENTRY_GAP over the shelf, in front of the cupboard then inside it; the
        # TCP from the item's pose in the hand (measured once held).
        for label, x, extra in (("before_cupboard", CUPBOARD.front_x - BEFORE_FRONT, {}),
                                ("into_cupboard", CUPBOARD.front_x + BEHIND_FRONT,
                                 dict(gripper=1.0, ignore_collisions=True, linear=True))):
            at = task_local(self.task_pose, (x, 0.0, CUPBOARD.shelf_z + ENTRY_GAP)).p
            in_hand = pose_in_hand(self.agent, item, grasp).p
            tcp = at - sapien.Pose(q=placed).to_transformation_matrix()[:3, :3] @ in_hand
            yield Waypoint(sapien.Pose(tcp, placed), name=label, anchor=self.cupboard.name, **extra)
