"""meat_off_grill — take the chicken or the steak off the grill and set it down beside it.

Variations (2, RLBench order): 0 chicken, 1 steak.
Randomisation: none inside the task; whole-task yaw +-pi.
Scene (RLBench's model is unavailable; this is our design): a black charcoal grill whose flat
0.24 x 0.36 m grate is 28.5 cm above the table, with a wooden side shelf at the same height on
its -y side. RLBench's keyframes all lie 0.30-0.45 m above the table, so both the grate and the
drop-off are elevated. On the grate, long axes along the task's x: a chicken drumstick (a
9 x 5.2 x 4.4 cm ellipsoid with a bone) at y = +0.08 and a 10 x 6.6 x 2.2 cm steak at y = -0.07.
Success: nothing grasped AND the chosen meat overlaps the ``success`` box on the shelf
(0.22 x 0.19 m, 0.10 m tall), RLBench's proximity sensor next to the grill.
Expert (5 waypoints; RLBench's are unknown beyond wp1 being the grasp): 12 cm above the meat, open;
top-down at the meat with the fingers across it, close (ignore_collisions); lift 12 cm
(ignore_collisions); 12 cm above the shelf's centre; 1 cm above the shelf, open. The first three are
rigid in the meat's frame (anchor ``chicken`` / ``steak``), the last two in the grill's (anchor
``grill``). The hand is the same in both, as the meat lies along the grill's x: its +x (the wrist
camera's side) toward the meat's -x end, which is the chicken's bone end and, for the steak (the same
turned by pi), the grill's -x; the fingers close along the grill's y, the hand's +y away from the shelf.
Every move is a straight Cartesian
line (``linear``), which the reset checks with 0.1 rad kept from the joint limits: a placement whose
hand yaw the wrist cannot take on the natural arm branch is re-drawn (about 1 in 5), instead of being
reached on a contorted branch whose joint-space moves sweep the hand through the grill.
The meats' ellipsoid meshes rest level on a face (a vertex down, they rolled over by 5-15 deg as
they settled, differently in every scene).
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.hand import TOP_DOWN
from polarnet_ms.sim.kitchen import GRILL, MEATS, build_grill, build_meat
from polarnet_ms.sim.poses import about_z
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("chicken", "steak")
TEMPLATES = ("take the {meat} off the grill", "pick up the {meat} and place it next to the grill",
             "remove the {meat} from the grill and set it down to the side")
MEAT_Y = {"chicken": 0.08, "steak": -0.07}      # on the grate, task frame
SHELF_CENTRE = np.array([0.0, sum(GRILL.shelf_y) / 2, GRILL.top])
SUCCESS_HALF = (0.11, 0.095, 0.05)               # the sensor box rests on the shelf
ABOVE, RELEASE_GAP = 0.12, 0.01
# The hand's yaw in the meat's frame (and, as the meat lies along the grill's x, in the grill's): TOP_DOWN's
# tool x is the frame's -x, so the hand's +x points to the meat's -x end (the chicken's bone) and the
# fingers close along the frame's y, across the meat.
GRASP_YAW = 0.0


@register_task("meat_off_grill")
class MeatOffGrill(RLBenchEnv):
    variations = Variations.product(TEMPLATES, meat=OPTIONS)
    task_bounds = ((-GRILL.half_x, GRILL.half_x), (GRILL.shelf_y[0], GRILL.half_y))
    feasibility_joint_margin = 0.1  # rad: a line accepted at reset must not break from the arm's actual start

    def load_task(self):
        self.grill = build_grill(self.scene)
        self.meats = [build_meat(self.scene, name) for name in OPTIONS]

    def init_episode(self, values, rng):
        self.meat = OPTIONS.index(values.meat)  # into self.meats
        self.grill.set_pose(self.task_pose)
        for name, meat in zip(OPTIONS, self.meats):
            meat.set_pose(self.task_pose * sapien.Pose(p=[0.0, MEAT_Y[name], GRILL.top + MEATS[name].rest_height]))
            meat.set_linear_velocity(np.zeros(3))
            meat.set_angular_velocity(np.zeros(3))
        sensor = Volume(self.task_pose * sapien.Pose(p=SHELF_CENTRE + [0, 0, SUCCESS_HALF[2]]), half_size=SUCCESS_HALF)
        return ConditionSet([NothingGrasped(self.agent, self.graspable()),
                             DetectedIn(self.meats[self.meat], sensor)])

    def graspable(self):
        return list(self.meats)

    def expert(self):
        name, shape = self.values.meat, MEATS[self.values.meat]
        meat, grill = self.meats[self.meat].pose.sp, self.grill.pose.sp
        hand = about_z(GRASP_YAW) * TOP_DOWN
        at = lambda frame, xyz: frame * sapien.Pose(p=np.asarray(xyz, dtype=np.float64)) * hand  # noqa: E731
        grasp = shape.grasp_above_centre
        yield Waypoint(at(meat, [0, 0, grasp + ABOVE]), gripper=1.0, linear=True, name="above_meat", anchor=name)
        yield Waypoint(at(meat, [0, 0, grasp]), gripper=0.0, ignore_collisions=True, linear=True, name="grasp",
                       anchor=name)
        yield Waypoint(at(meat, [0, 0, grasp + ABOVE]), ignore_collisions=True, linear=True, name="lift", anchor=name)
        release = SHELF_CENTRE + [0, 0, shape.rest_height + grasp + RELEASE_GAP]
        yield Waypoint(at(grill, release + [0, 0, ABOVE]), linear=True, name="above_shelf", anchor="grill")
        yield Waypoint(at(grill, release), gripper=1.0, linear=True, name="release", anchor="grill")
