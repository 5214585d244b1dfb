"""put_money_in_safe — take the stack of bank notes from the top of the safe and put it on a shelf.

Variations (3, RLBench order): the shelf, 0 bottom, 1 middle, 2 top.
Randomisation: the money is sampled on a 0.223 x 0.283 m boundary on the safe's top (yaw in
[0, pi/2] relative to the safe); whole-task yaw in [0, pi/2].
Scene: a static safe (0.24 deep x 0.31 wide x 0.494 m tall) at (-0.048, -0.25), yaw -70 deg, its
open front facing (-0.34, 0.94) in the task frame; shelf surfaces 0.019 / 0.164 / 0.319 m above
the table; the door, open 180 deg about its hinge, stands flat beside the front face. A dynamic
stack of notes (13.6 x 6.6 x 3.2 cm, 0.5 kg) lies on the top.
Success: nothing grasped AND the money overlaps the chosen shelf's detector (0.20 x 0.20 m, 1 cm
high, on the shelf surface, centred in the safe).
Expert (6 waypoints; RLBench has 5): 10 cm back along the approach from the grasp, open; the
grasp, close (linear, ignore_collisions); lift 10 cm (linear, ignore_collisions); a straight transit
to 6 cm above the safe's top in front of it (linear: a joint-space move there can end on a branch,
shoulder near its limit, from which the descent has no continuous IK); straight down to in front of the chosen
shelf, the notes 2 cm
outside the front and 1.5 cm above their drop (linear); straight in onto the shelf, the notes 5 mm
above it and their near end 2.5 cm inside the front, open (linear, ignore_collisions). The hand
approaches along the notes' length, pitched 30 deg down, fingers closing across their width 2.5 cm
from one end (RLBench: a similar tilted side grasp), and puts them in lengthwise through the front,
so the flat hand fits between the shelves. The put-in heading is the safe's inward axis turned 20
deg towards its door side (the notes then lie 20 deg askew, off the centre line away from the
hand's wide end): pointing straight in, the hand holding the notes in front of the safe has its
wrist over the robot's base.
Frames: the grasp is fixed in the notes' frame (anchor ``dollar_stack``) and the put-in in the
safe's (``safe_body``); neither depends on the robot. Of the notes' two ends the hand grips the one
that has it pointing into the safe-frame quadrant between the inward and the door-side axes: the
notes' yaw is drawn in [0, pi/2] in the safe's frame, so this end never switches (it would at
-pi/4 and 3pi/4). An earlier rule took the end that pointed the hand away from the robot (the other
end for notes turned beyond ~75 deg) and skewed the put-in by the robot's line of sight (+-20 deg,
the sign flipping where the safe faces the robot square on; in the yaws the footprint admits, 72-90
deg, it was always +20, up to 2 deg less). Placements whose grasp is then out of reach are re-drawn
by the reset's reachability check.
Deviations: RLBench's notes are 9.3 cm wide and attached to the gripper; the Panda opens 8 cm,
so ours are 6.6 cm wide (a dollar bill's width) and held by friction alone (solved with 40 PhysX
position iterations, as other carried objects). RLBench's wp2 is one transit point beside the
safe at the notes' height (its attached notes pass through the safe's top); ours lifts them
straight up first, then transits in front of the safe and comes down outside it: a free
joint-space move to the shelf lets the notes, 11 cm ahead of the TCP, clip the safe. Its wp3 is
12.5 cm in front of the shelf; ours about 18 cm, so the notes start fully outside. The put-in
ignores collisions because our planner counts the held notes as part of the hand.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.blocks import build_gripped_bar
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.hand import pitched_grasp
from polarnet_ms.sim.lamp_and_safe import (
    MONEY_FRICTION,
    MONEY_MASS,
    MONEY_RGB,
    MONEY_SIZE,
    MONEY_SOLVER_ITERATIONS,
    SAFE,
    build_safe,
)
from polarnet_ms.sim.poses import about_z, task_local, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("bottom", "middle", "top")  # the safe's shelves 0, 1, 2
TEMPLATES = ("put the money away in the safe on the {shelf} shelf", "leave the money on the {shelf} shelf on the safe",
             "place the stack of bank notes on the {shelf} shelf of the safe")
SAFE_XY, SAFE_YAW = (-0.048, -0.25), np.deg2rad(-70.0)
TOP_BOUNDARY_HALF = (0.1115, 0.1415)            # on the safe's top, in the safe's frame
DETECTOR_HALF = (0.10, 0.10, 0.005)
PITCH = np.deg2rad(30.0)                        # the approach, below horizontal
GRIP_FROM_END = 0.025                           # finger pads' centre from the notes' near end
GRIP_ABOVE_CENTRE = 0.003                       # TCP above the notes' mid-height: the fingertips clear the support
PRE_GRASP, LIFT = 0.10, 0.10
SKEW = np.deg2rad(20.0)                         # the put-in heading from the safe's axis (see PutMoneyInSafe._put_in)
HAND_CLEARING = 0.09                            # the notes' sideways offset per unit sin(skew) (m)
DROP_INSIDE = 0.025                             # the notes' near end this far inside the front when put down
OUTSIDE = 0.02                                  # ... and their far end this far outside it in front of the shelf
IN_FRONT_RAISE = 0.015
TRANSIT_Z = SAFE.height + 0.06                  # TCP height (task frame) of the transit in front of the safe
DROP_GAP = 0.005


def _footprint(corners_xy, xy, yaw) -> tuple[tuple[float, float], tuple[float, float]]:
    """((xmin, xmax), (ymin, ymax)) of the points ``corners_xy`` turned by ``yaw`` and moved to ``xy``."""
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.asarray(corners_xy) @ np.array([[c, s], [-s, c]]) + np.asarray(xy)
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    return (float(x0), float(x1)), (float(y0), float(y1))


@register_task("put_money_in_safe")
class PutMoneyInSafe(RLBenchEnv):
    variations = Variations.product(TEMPLATES, shelf=OPTIONS)
    feasibility_joint_margin = 0.15  # rad: the carried notes' poses are predicted at reset (demos 92.6 -> 95 %)
    base_rotation_bounds = (0.0, np.pi / 2)
    # The safe's footprint with the open door (the door spans local y 0.155..0.465 in front of it).
    task_bounds = _footprint([(x, y) for x in (SAFE.front_x - SAFE.door_thickness, SAFE.depth / 2)
                              for y in (-SAFE.width / 2, 1.5 * SAFE.width)], SAFE_XY, SAFE_YAW)

    def load_task(self):
        self.safe = build_safe(self.scene)
        self.money = build_gripped_bar(self.scene, "dollar_stack", MONEY_SIZE, MONEY_RGB, MONEY_MASS, MONEY_FRICTION,
                                       MONEY_SOLVER_ITERATIONS)

    def init_episode(self, values, rng):
        self.shelf = OPTIONS.index(values.shelf)  # into SAFE.shelf_tops
        safe = task_local(self.task_pose, (*SAFE_XY, 0.0), SAFE_YAW)
        self.safe.set_pose(safe)
        xy, yaw = SpawnBoundary(centre=(0.0, 0.0), half_size=TOP_BOUNDARY_HALF).sample(
            rng, (MONEY_SIZE[0] / 2, MONEY_SIZE[1] / 2), yaw_range=(0.0, np.pi / 2))
        self.money.set_pose(safe * yaw_pose([xy[0], xy[1], SAFE.height + MONEY_SIZE[2] / 2], yaw))
        self.money.set_linear_velocity(np.zeros(3))
        self.money.set_angular_velocity(np.zeros(3))
        detector = Volume(safe * sapien.Pose(p=[SAFE.interior_centre_x, 0.0, SAFE.shelf_tops[self.shelf]
                                                + DETECTOR_HALF[2]]), half_size=DETECTOR_HALF)
        return ConditionSet([NothingGrasped(self.agent, self.graspable()), DetectedIn(self.money, detector)])

    def graspable(self):
        return [self.money]

    def _put_in(self) -> tuple[np.ndarray, np.ndarray, float]:
        """How the notes go in: (world heading (3,), the notes' centre on the shelf (3,), the
        distance back along the heading at which they are fully outside the front).

        The heading is the safe's inward axis turned SKEW anticlockwise (towards the door's side),
        fixed in the safe's frame: a hand pointing straight in from in front of the safe, nearly
        away from the robot here, puts its wrist over the robot's base. A skewed hand's 21 cm width
        reaches sideways into the safe, so the notes are put down off the centre line, away from
        the side its wide end points to."""
        safe = self.safe.pose.sp
        inward = safe.to_transformation_matrix()[:3, 0]
        skew = SKEW
        heading = about_z(skew).to_transformation_matrix()[:3, :3] @ inward
        half_depth = MONEY_SIZE[0] / 2 * np.cos(skew) + MONEY_SIZE[1] / 2 * abs(np.sin(skew))   # along the safe's x
        centre = safe * sapien.Pose(p=[SAFE.front_x + DROP_INSIDE + half_depth, HAND_CLEARING * np.sin(skew),
                                       SAFE.shelf_tops[self.shelf] + MONEY_SIZE[2] / 2 + DROP_GAP])
        return heading, centre.p, (DROP_INSIDE + 2 * half_depth + OUTSIDE) / np.cos(skew)

    def expert(self):
        up = np.array([0.0, 0.0, 1.0])
        money = self.money.pose.sp
        length = money.to_transformation_matrix()[:3, 0]
        # Of the notes' two ends, grip the one towards the safe's front and its right (-y), the hand
        # pointing along the notes into the quadrant between the safe's inward (+x) and door (+y) axes.
        diagonal = self.safe.pose.sp.to_transformation_matrix()[:3, :2].sum(axis=1)
        along = length if length @ diagonal >= 0 else -length
        reach = MONEY_SIZE[0] / 2 - GRIP_FROM_END
        grasp = pitched_grasp(money.p - reach * along + GRIP_ABOVE_CENTRE * up, along, PITCH)
        approach = grasp.to_transformation_matrix()[:3, 2]
        notes, safe = self.money.name, self.safe.name
        yield Waypoint(sapien.Pose(grasp.p - PRE_GRASP * approach, grasp.q), gripper=1.0, name="pre_grasp",
                       anchor=notes)
        yield Waypoint(grasp, gripper=0.0, ignore_collisions=True, linear=True, name="grasp", anchor=notes)
        yield Waypoint(sapien.Pose(grasp.p + LIFT * up, grasp.q), ignore_collisions=True, linear=True, name="lift",
                       anchor=notes)

        heading, drop_centre, back_off = self._put_in()
        drop = drop_centre - reach * heading + GRIP_ABOVE_CENTRE * up
        put = pitched_grasp(drop, heading, PITCH)
        in_front = drop - back_off * heading + IN_FRONT_RAISE * up
        transit = np.array([in_front[0], in_front[1], self.task_pose.p[2] + TRANSIT_Z])
        yield Waypoint(sapien.Pose(transit, put.q), linear=True, name="transit", anchor=safe)
        yield Waypoint(sapien.Pose(in_front, put.q), linear=True, name="in_front_of_shelf", anchor=safe)
        yield Waypoint(put, gripper=1.0, ignore_collisions=True, linear=True, name="on_shelf", anchor=safe)
