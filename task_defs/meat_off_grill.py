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
Expert (5 waypoints; RLBench's are unknown beyond wp1 being the grasp): 12 cm above the meat,
open; top-down at the meat with the fingers across it, close (ignore_collisions); lift 12 cm
(ignore_collisions); 12 cm above the shelf's centre; 1 cm above the shelf, open. Of the two
equivalent top-down grasps (flipped by pi about the approach axis) the expert takes the one that
centres the wrist joint.
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import ConditionSet, DetectedIn, NothingGrasped, Volume
from polarnet_ms.sim.kitchen import GRILL, MEATS, build_grill, build_meat
from polarnet_ms.sim.poses import wrist_centred_yaw, yaw_pose
from polarnet_ms.sim.waypoints import TOP_DOWN, Waypoint

OPTIONS = ("chicken", "steak")
MEAT_Y = {"chicken": 0.08, "steak": -0.07}      # on the grate, task frame
SHELF_CENTRE = np.array([0.0, sum(GRILL.shelf_y) / 2, GRILL.top])
SUCCESS_HALF = (0.11, 0.095, 0.05)               # the sensor box rests on the shelf
ABOVE, RELEASE_GAP = 0.12, 0.01


@register_task("MeatOffGrill-v1")
class MeatOffGrill(RLBenchEnv):
    task_name = "meat_off_grill"
    variation_count = 2
    task_bounds = ((-GRILL.half_x, GRILL.half_x), (GRILL.shelf_y[0], GRILL.half_y))

    def load_task(self):
        self.grill = build_grill(self.scene)
        self.meats = [build_meat(self.scene, name) for name in OPTIONS]

    @classmethod
    def instructions(cls, variation):
        option = OPTIONS[variation]
        return [f"take the {option} off the grill", f"pick up the {option} and place it next to the grill",
                f"remove the {option} from the grill and set it down to the side"]

    def init_episode(self, variation, rng):
        self.grill.set_pose(self.task_pose)
        for name, meat in zip(OPTIONS, self.meats):
            meat.set_pose(self.task_pose * sapien.Pose(p=[0.0, MEAT_Y[name], GRILL.top + MEATS[name].half_size[2]]))
            meat.set_linear_velocity(np.zeros(3))
            meat.set_angular_velocity(np.zeros(3))
        sensor = Volume(self.task_pose * sapien.Pose(p=SHELF_CENTRE + [0, 0, SUCCESS_HALF[2]]), half_size=SUCCESS_HALF)
        return ConditionSet([NothingGrasped(self.agent, self.graspable()),
                             DetectedIn(self.meats[variation], sensor)])

    def graspable(self):
        return list(self.meats)

    def expert(self):
        up = np.array([0.0, 0.0, 1.0])
        meat, shape = self.meats[self.variation].pose.sp, MEATS[OPTIONS[self.variation]]
        long_axis = meat.to_transformation_matrix()[:3, 0]
        # TOP_DOWN's fingers close along tool y: at the meat's yaw they close across its long axis.
        yaw = wrist_centred_yaw(np.arctan2(long_axis[1], long_axis[0]), meat.p, 0.0)
        down = (yaw_pose([0, 0, 0], yaw) * TOP_DOWN).q
        grasp = meat.p + shape.grasp_above_centre * up
        yield Waypoint(sapien.Pose(grasp + ABOVE * up, down), gripper=1.0, name="above_meat")
        yield Waypoint(sapien.Pose(grasp, down), gripper=0.0, ignore_collisions=True, name="grasp")
        yield Waypoint(sapien.Pose(grasp + ABOVE * up, down), ignore_collisions=True, name="lift")
        shelf = (self.task_pose * sapien.Pose(p=SHELF_CENTRE)).p
        release = shelf + (shape.half_size[2] + shape.grasp_above_centre + RELEASE_GAP) * up
        yield Waypoint(sapien.Pose(release + ABOVE * up, down), name="above_shelf")
        yield Waypoint(sapien.Pose(release, down), gripper=1.0, name="release")
