"""insert_onto_square_peg — slide the square ring onto the pillar (spoke) of the named colour.

Variations (20, RLBench order): the target pillar's colour is ``COLORS[index]``.
Randomisation: which of the three pillars is the target (uniform); the other two get two distinct
colours drawn from the 19 others; the ring is sampled on a 0.40 x 0.20 m boundary centred at
(0, 0.10) (yaw +-pi); whole-task yaw +-pi.
Scene: a static grey base 0.40 x 0.10 x 0.02 m at (0, -0.075) with three static square pillars,
0.025 x 0.025 x 0.12 m (tops 0.14 m above the table), at x = -0.125, 0, 0.125; a dynamic light-blue
(0.23, 0.75, 1.0) square ring, 0.05 m outside, 0.033 m inside (4 mm play on every side of a
pillar), 1 cm tall, 20 g.
Success: the ring overlaps all four of RLBench's detectors around the target pillar's foot (thin
boxes 0.04 x 0.01 m, 0.05 m tall from the table, at (0, +0.02), (0, -0.023), (-0.02, -0.005),
(+0.02, -0.005) from its axis), i.e. it encircles the pillar down on the base.
Expert (5 waypoints, RLBench's): 0.10 m above the ring, open; at the ring, the open fingers
straddling it and closing on two opposite outer faces, fingertips 3 mm above the table, close
(ignore_collisions); lift to 0.22 m (ignore_collisions); 0.217 m above the target pillar, the ring
turned square to it; down to 0.129 m, the ring 2.35 cm below the pillar's top, open
(ignore_collisions, linear). Each carry pose comes from the ring's pose in the hand just before
the move. The fingers close across the pair of faces whose normal is nearer the task's x (the
20 cm wide hand then stays clear of the pillars), the hand's x axis along the task's -y (towards
the pillars).

Frames: the three ring poses are fixed in the ring's frame (anchor ``square_ring``) and the two
over the pillar in the target pillar's (``square_base_pillar<k>``, given the ring's pose in the
hand). The face pair follows the layout (the base's long axis), so it switches by pi/2 only where
the ring lies 45 deg from the task's axes (its four-fold symmetry, unavoidable); of the two hands
pi apart that close on that pair, always the one with its x axis towards the pillars (an earlier
rule chose by the wrist's joint centre, i.e. by the direction from the robot, and flipped between
neighbouring scenes). Over the pillar the hand's yaw is then the pillar's turned -pi/2, every time.
Placements where that hand takes the wrist within 0.15 rad of a joint limit at the grasp or over
the turn to the pillar are re-drawn by the reset's reachability check (its joint margin).

Deviations: heights are our TCP's (the finger pads' centre), not RLBench's tip. RLBench attaches
the ring to the hand; here it is held by friction, so the grasp ignores collisions (the
fingertips pass within the planner's margin of the table) and the final descent is a straight
line; the ring's island is solved with more PhysX iterations (``shapes.GRIPPED_SOLVER_ITERATIONS``)
so that the pinch converges. The ring's inner size is not in the spec; ours leaves 4 mm of play.
"""

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, sensor_box
from polarnet_ms.sim.furniture import PEG, build_peg_base
from polarnet_ms.sim.hand import TOP_DOWN, carry_held
from polarnet_ms.sim.poses import nearest_equivalent, raised, task_local, yaw_of, yaw_pose
from polarnet_ms.sim.shapes import RING, build_square_ring
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

BASE_Y = -0.075
BOUNDARY_CENTRE, BOUNDARY_HALF = (0.0, 0.10), (0.20, 0.10)
# RLBench's four detectors around the pillar's axis: (x, y) offset, footprint (x, y); 0.05 m tall.
DETECTORS = [((0.0, 0.02), (0.04, 0.01)), ((0.0, -0.023), (0.04, 0.01)),
             ((-0.02, -0.005), (0.01, 0.04)), ((0.02, -0.005), (0.01, 0.04))]
DETECTOR_HEIGHT = 0.05
GRASP_Z = 0.0125                        # TCP above the table: fingertips 3 mm above it
ABOVE, LIFT_Z, ABOVE_PILLAR_Z, RELEASE_Z = 0.10, 0.22, 0.217, 0.129

TEMPLATES = ("put the ring on the {colour} spoke", "slide the ring onto the {colour} colored spoke",
             "place the ring onto the {colour} spoke")


@register_task("insert_onto_square_peg")
class InsertOntoSquarePeg(RLBenchEnv):
    variations = Variations.product(TEMPLATES, colour=COLORS)
    task_bounds = ((-0.20, 0.20), (-0.125, 0.20))  # the base and the ring's boundary
    feasibility_joint_margin = 0.15  # rad: the carried ring's poses are predicted at reset

    def load_task(self):
        self.base, self.pillars = build_peg_base(self.scene, "square_base")
        self.ring = build_square_ring(self.scene, "square_ring")

    def init_episode(self, values, rng):
        self.base.set_pose(task_local(self.task_pose, (0.0, BASE_Y, 0.0)))
        for x, pillar in zip(PEG.pillar_x, self.pillars):
            pillar.set_pose(task_local(self.task_pose, (x, BASE_Y, PEG.base[2])))
        self.target = int(rng.integers(len(self.pillars)))
        others = rng.choice([i for i, c in enumerate(COLORS) if c != values.colour], size=2, replace=False)
        colours = iter(int(i) for i in others)
        for k, pillar in enumerate(self.pillars):
            set_color(pillar, values.colour.rgb if k == self.target else COLORS[next(colours)].rgb)
        boundary = SpawnBoundary(centre=BOUNDARY_CENTRE, half_size=BOUNDARY_HALF)
        xy, yaw = boundary.sample(rng, (RING.outer / 2, RING.outer / 2))
        self.ring.set_pose(task_local(self.task_pose, (xy[0], xy[1], RING.height / 2), yaw))
        self.ring.set_linear_velocity(np.zeros(3))
        self.ring.set_angular_velocity(np.zeros(3))
        axis = (PEG.pillar_x[self.target], BASE_Y)
        return ConditionSet([DetectedIn(self.ring, sensor_box(self.task_pose, (axis[0] + dx, axis[1] + dy), size, 0.0,
                                                              DETECTOR_HEIGHT))
                             for (dx, dy), size in DETECTORS])

    def graspable(self):
        return [self.ring]

    def expert(self):
        ring = self.ring.pose.sp
        pillar = task_local(self.task_pose, (PEG.pillar_x[self.target], BASE_Y, 0.0))
        target_yaw = nearest_equivalent(yaw_of(pillar), yaw_of(ring), np.pi / 2)  # square to the pillar
        # TOP_DOWN closes the fingers along the hand's y: across the ring's x or its y faces, the pair
        # whose normal is nearer the task's x, so that the 20 cm wide hand stays clear of the pillars.
        closing = nearest_equivalent(yaw_of(ring), yaw_of(self.task_pose), np.pi / 2)
        # Of the two hands closing so (pi apart), the one whose x axis points along the task's -y
        # (from the ring's side of the base towards the pillars; yaw_pose(p, yaw) * TOP_DOWN has it along yaw).
        yaw = closing - np.pi / 2
        grasp = yaw_pose([ring.p[0], ring.p[1], self.task_pose.p[2] + GRASP_Z], yaw) * TOP_DOWN
        ring_name, pillar_name = self.ring.name, self.pillars[self.target].name
        yield Waypoint(raised(grasp, ABOVE), gripper=1.0, name="above_ring", anchor=ring_name)
        yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, name="grasp", anchor=ring_name)
        yield Waypoint(raised(grasp, LIFT_Z - GRASP_Z), ignore_collisions=True, name="lift", anchor=ring_name)
        # The ring's frame over the pillar when the TCP would be at task height tcp_z with the planned grasp.
        over = lambda tcp_z: [*pillar.p[:2], self.task_pose.p[2] + tcp_z - GRASP_Z + RING.height / 2]  # noqa: E731
        yield Waypoint(carry_held(self.agent, self.ring, grasp, ring, over(ABOVE_PILLAR_Z), target_yaw),
                       name="above_pillar", anchor=pillar_name)
        yield Waypoint(carry_held(self.agent, self.ring, grasp, ring, over(RELEASE_Z), target_yaw), gripper=1.0,
                       ignore_collisions=True, linear=True, name="release", anchor=pillar_name)

