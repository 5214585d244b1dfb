"""place_shape_in_shape_sorter ("sort shape") — put the named shape through its hole in the sorter.

Variations (5, RLBench order): cube, cylinder, triangular prism, star, moon.
Randomisation: all five shapes are sampled on a 0.421 x 0.3005 m boundary centred at (0, 0.125)
(yaw +-pi, centres at least 0.05 m apart), the target first: it is re-sampled where the expert's
hand over its grasp would meet the sorter, and each other shape where it would stand within the
target's open fingers (3 mm margin); whole-task yaw +-pi.
Scene: a static shape-sorter box at (0, -0.15): a 0.20 x 0.20 m plate, 1 cm thick, its top 0.13 m
above the table, on four walls. Its holes (task frame, RLBench's drop points): star (0, -0.149),
moon (0.059, -0.202) turned 130 deg, triangular prism (0.050, -0.095), cube (-0.049, -0.101),
cylinder (-0.050, -0.198); each is its shape's footprint grown by 2 mm on every side, cut
through the plate as convex pieces. Five dynamic prisms standing on the table: a 4.18 cm cube
(0, 0.85, 1), a 4.75 cm x 4.18 cm cylinder (24 sides, (1, 0.41, 1)), a triangular prism of side
4.6 cm (4.0 cm high triangle), 3.9 cm long ((1, 0.7, 0.7)), a five-pointed star 5.3 cm across
with blunted tips, 3.5 cm thick (yellow), and a 6 x 4 cm crescent moon, 3.5 cm thick, with a
2.2 cm flat at the bottom of its bite (light green).
Success: the shape overlaps a 0.16 x 0.16 m box under the sorter's centre, from the table up
0.10 m, i.e. it is inside the sorter (RLBench: no NothingGrasped).
Expert (5 waypoints, RLBench's): 7.5 cm above the grasp; straight down (linear) to the grasp,
top-down with the fingers across the shape 1.2 cm below its top, close (ignore_collisions); straight
up (linear) until the TCP is 6.4 cm above the plate (ignore_collisions) (these three rigid in the
shape's frame, anchor: the shape); 5 cm above the drop pose; straight down (linear) to the drop
pose, the shape turned to its hole (modulo its symmetry) with its bottom 8 mm into the hole (the
arm stops ~3 mm short), open (ignore_collisions) (these two rigid in the sorter's frame, anchor
``shape_sorter``; the TCP from the shape's pose in the hand just before the move). The carry to
above the hole is checked at reset (the shape not yet held) as the straight line the evaluator
tries first, and planned in joint space once the shape is held: declared straight, it had no
continuous IK from where the arm's first, planned move had left it in 3 of 100 demos, although the
reset's check had found one from its own IK solution. Grasp rule: each shape has one grasp across it (its
first grip axis: between
faces for the cube; vertex to opposite side for the prism; tip against opposite tip for the star;
across the cylinder; from the moon's back into its bite), fingers in a fixed order, so the drop
is one TCP pose in the sorter's frame. Of the grasps the shape's symmetry makes look the same
(the cube's 4, the prism's 3, the star's 5, the cylinder's 24; the moon has one), the expert takes
the one that needs the smallest turn to put the shape in its hole (at most half its symmetry
period; up to pi for the moon). A placement whose waypoints the arm cannot reach within 0.15 rad
of its joint limits (the wrist past its limit over the turn, most often with the moon; ~15 % of
first placements) is re-drawn at reset by the base class. Remaining failures (3 of seeds
2000-2099): the moon (2) or the star (1), over its hole, jams or tilts on the plate's edge as it
goes in or as the fingers open (the arm lags its straight drop by up to 5 mm, the holes leave 2).
Deviations: the cylinder is 4.75 cm across (RLBench 4.55 cm) so that it cannot pass the cube's
hole, which a 2 mm clearance would otherwise allow; RLBench's cylinder starts tilted and falls
during the settling steps, ours stands upright. The star's tips and the moon's bite are flattened
where the finger pads press (a pad on a sharp edge jitters and flings the shape when it opens).
RLBench attaches the grasped shape to the hand; here it is held by friction, so the lift clears
the sorter (RLBench lifts 7.5 cm, below the sorter's top, and then plans round it: our arm's
tracking lag cut that corner and knocked the shape out of the fingers), and the drop goes
straight down (linear) to put the shape's bottom into its hole before the fingers open. The
sorter's top height (RLBench's proxy geometry is ambiguous between 0.085 and 0.14 m) and the
star's and moon's thickness are our choices.
"""

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import DetectedIn, sensor_box
from polarnet_ms.sim.furniture import SORTER, build_shape_sorter
from polarnet_ms.sim.hand import TOP_DOWN, carry_held, grasping
from polarnet_ms.sim.polygons import offset_polygon, placed
from polarnet_ms.sim.poses import nearest_equivalent, raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.shapes import SORTER_SHAPES, build_sorter_shape
from polarnet_ms.sim.spawn import BoundaryError, SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("cube", "cylinder", "triangular prism", "star", "moon")
TEMPLATES = ("put the {shape} in the shape sorter", "pick up the {shape} and put it in the sorter",
             "place the {shape} into its slot in the shape sorter", "slot the {shape} into the shape sorter")
SORTER_AT = np.array([0.0, -0.15])
HOLES = {"star": (0.0, -0.149, np.pi / 2), "moon": (0.059, -0.202, np.deg2rad(130.0)),   # (x, y, yaw), task frame
         "triangular prism": (0.050, -0.095, 0.0), "cube": (-0.049, -0.101, 0.0), "cylinder": (-0.050, -0.198, 0.0)}
HOLE_CLEARANCE = 0.002
BOUNDARY_CENTRE, BOUNDARY_HALF, MIN_DISTANCE = (0.0, 0.125), (0.2105, 0.15025), 0.05
SUCCESS_EDGE, SUCCESS_HEIGHT = 0.16, 0.10
ABOVE, ABOVE_HOLE = 0.075, 0.05
GRIP_BELOW_TOP = 0.012
LIFT_ABOVE_PLATE = 0.064      # TCP above the plate after the lift: the shapes' bottoms clear it by 3.5 cm or more
DROP_DEPTH = 0.008            # the shape's bottom below the plate's top when released (~3 mm less: the arm lags)
# Points of the open fingers (4-6 cm from the TCP, 1.1 cm either side) and of the hand's body (21 x
# 6.4 cm), in the hand's (closing, across) plane.
FINGERS = np.array([[sign * r, a] for sign in (-1, 1) for r in (0.04, 0.05, 0.06) for a in (-0.011, 0.0, 0.011)])
HAND = np.array([[r, a] for r in np.linspace(-0.105, 0.105, 8) for a in (-0.032, 0.0, 0.032)])
HAND_CLEARANCE = 0.003
SPAWN_TRIES = 20              # samples per shape, and fresh boundaries, before giving up


def hole_footprint(name: str) -> np.ndarray:
    """The hole for shape ``name`` in the sorter frame."""
    x, y, yaw = HOLES[name]
    return placed(offset_polygon(SORTER_SHAPES[name].footprint, HOLE_CLEARANCE), np.array([x, y]) - SORTER_AT, yaw)


def grasp_plan(name: str, xy, yaw: float, hole_yaw: float) -> tuple[np.ndarray, float, float]:
    """(TCP (x, y), hand yaw, the shape's yaw in its hole) for shape ``name`` standing at ``xy``
    turned ``yaw``, its hole turned ``hole_yaw`` (all in one frame: task or world).

    The drop pose is one pose in the sorter's frame: the hand over the hole as the shape's first
    grip axis (``grip_axes[0]``, fingers closing along it, the hand's yaw ``axis - pi/2``) holds the
    shape set square in its hole. The shape goes in at the yaw, among its symmetric ones, nearest
    to its yaw now (a turn of at most half its period); the grasp is that axis turned with it: a
    grasp the shape's look cannot tell from the canonical one, chosen by the hole."""
    spec = SORTER_SHAPES[name]
    target = nearest_equivalent(hole_yaw, yaw, spec.period)
    in_shape = hole_yaw - target          # a multiple of the period: the same grasp to the eye
    axis = spec.grip_axes[0]
    centre = placed(spec.grip_centre(axis)[None], xy, yaw + in_shape)[0]
    return centre, yaw + in_shape + axis - np.pi / 2, target


def hand_points(tcp_xy, hand_yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(open fingers, hand body) points of a top-down hand at ``tcp_xy`` turned ``hand_yaw``."""
    closing = hand_yaw + np.pi / 2        # TOP_DOWN closes along the hand's y
    c, s = np.cos(closing), np.sin(closing)
    return tuple(np.asarray(tcp_xy) + points @ np.array([[c, s], [-s, c]]) for points in (FINGERS, HAND))


def sorter_gap(points) -> float:
    """Smallest gap (m) from task-frame ``points`` to the sorter's footprint."""
    outside = np.maximum(np.abs(np.asarray(points) - SORTER_AT) - SORTER.size / 2, 0.0)
    return float(np.linalg.norm(outside, axis=1).min())


@register_task("place_shape_in_shape_sorter")
class PlaceShapeInShapeSorter(RLBenchEnv):
    variations = Variations.product(TEMPLATES, shape=OPTIONS)
    task_bounds = ((-0.2105, 0.2105), (-0.25, 0.27525))  # the sorter and the spawn boundary
    feasibility_joint_margin = 0.15  # rad: near its limits the arm strays off the straight drop and the shape tilts out

    def load_task(self):
        self.sorter = build_shape_sorter(self.scene, "shape_sorter", [hole_footprint(n) for n in OPTIONS])
        self.shapes = [build_sorter_shape(self.scene, SORTER_SHAPES[name]) for name in OPTIONS]

    def init_episode(self, values, rng):
        self.shape = OPTIONS.index(values.shape)  # into OPTIONS and self.shapes
        self.sorter.set_pose(task_local(self.task_pose, (*SORTER_AT, 0.0)))
        for (xy, yaw), name, actor in zip(self._spawn(rng, self.shape), OPTIONS, self.shapes):
            actor.set_pose(task_local(self.task_pose, (xy[0], xy[1], SORTER_SHAPES[name].height / 2), yaw))
            actor.set_linear_velocity(np.zeros(3))
            actor.set_angular_velocity(np.zeros(3))
        inside = sensor_box(self.task_pose, SORTER_AT, (SUCCESS_EDGE, SUCCESS_EDGE), 0.0, SUCCESS_HEIGHT)
        return DetectedIn(self.shapes[self.shape], inside)

    def _spawn(self, rng, chosen: int) -> list:
        """[(xy, yaw)] of the five shapes (task frame, OPTIONS order) from a fresh boundary until
        all fit: the target first, re-sampled where the hand over its grasp (``grasp_plan``) would
        meet the sorter; then the others, each re-sampled where it would stand within the target's
        open fingers."""
        order = [chosen] + [k for k in range(len(OPTIONS)) if k != chosen]
        target = OPTIONS[chosen]
        hole_yaw = HOLES[target][2]
        for _ in range(SPAWN_TRIES):
            boundary = SpawnBoundary(centre=BOUNDARY_CENTRE, half_size=BOUNDARY_HALF)
            spots = {}
            try:
                for k in order:
                    spec = SORTER_SHAPES[OPTIONS[k]]
                    for _ in range(SPAWN_TRIES):
                        xy, yaw = boundary.sample(rng, np.abs(spec.footprint).max(axis=0), min_distance=MIN_DISTANCE)
                        if k == chosen:
                            fingers, hand = hand_points(*grasp_plan(target, xy, yaw, hole_yaw)[:2])
                            clear = sorter_gap(np.vstack([fingers, hand])) >= HAND_CLEARANCE
                        else:
                            fingers, _ = hand_points(*grasp_plan(target, *spots[chosen], hole_yaw)[:2])
                            clear = (np.linalg.norm(fingers - xy, axis=1) - spec.radius).min() >= HAND_CLEARANCE
                        if clear:
                            spots[k] = (xy, yaw)
                            break
                        boundary.placed.pop()
                    else:
                        raise BoundaryError("no spot clear of the hand")
            except BoundaryError:
                continue
            return [spots[k] for k in range(len(OPTIONS))]
        raise BoundaryError("the five shapes do not fit their boundary")

    def graspable(self):
        return list(self.shapes)

    def expert(self):
        name = self.values.shape
        spec, shape = SORTER_SHAPES[name], self.shapes[self.shape]
        pose = shape.pose.sp
        hole_x, hole_y, hole_yaw = HOLES[name]
        hole = task_local(self.task_pose, (hole_x, hole_y, 0.0), hole_yaw)
        centre, yaw, target_yaw = grasp_plan(name, pose.p[:2], yaw_of(pose), yaw_of(hole))
        grasp = yaw_pose([centre[0], centre[1], self.task_pose.p[2] + spec.height - GRIP_BELOW_TOP], yaw) * TOP_DOWN
        yield Waypoint(raised(grasp, ABOVE), name="above_shape", anchor=shape.name)
        yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, linear=True, name="grasp", anchor=shape.name)
        lift_z = self.task_pose.p[2] + SORTER.top + LIFT_ABOVE_PLATE
        yield Waypoint(raised(grasp, lift_z - grasp.p[2]), ignore_collisions=True, linear=True, name="lift",
                       anchor=shape.name)
        # The shape's frame when its bottom is DROP_DEPTH into its hole; the TCP from the shape's
        # pose in the hand (measured once held).
        drop_at = [*hole.p[:2], self.task_pose.p[2] + SORTER.top - DROP_DEPTH + spec.height / 2]
        drop = lambda: carry_held(self.agent, shape, grasp, pose, drop_at, target_yaw)  # noqa: E731
        # Checked at reset (the shape not yet held) as the straight line the evaluator tries first;
        # once held, planned in joint space (the first move may have left the arm on another branch).
        checking = not grasping(self.agent, shape)
        yield Waypoint(raised(drop(), ABOVE_HOLE), linear=checking, name="above_hole", anchor=self.sorter.name)
        yield Waypoint(drop(), gripper=1.0, ignore_collisions=True, linear=True, name="drop", anchor=self.sorter.name)
