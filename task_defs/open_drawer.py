"""open_drawer — open the bottom, middle or top drawer of a chest of drawers.

Variations (3, RLBench order): 0 bottom, 1 middle, 2 top.
Randomisation: none inside the task; the whole task is placed with yaw in [-pi/8, pi/8].
Scene: a 0.38 m cube chest on 9 cm legs, front facing the task's +y; three drawers on prismatic
joints (0 -> 0.30 m, free sliding), each with a horizontal bar handle 3.5 cm proud of its front.
Success: the chosen drawer's joint moved more than 0.15 m (RLBench ``JointCondition``).
Expert (3 waypoints): 8.7 cm in front of the handle, gripper horizontal and pointing -y, open;
at the handle, close; pull 23.7 cm out along +y (ignore_collisions, linear). Every pose is fixed
in the chest's frame (anchor ``chest``): no choice depends on the robot or the world.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import JointMoved
from polarnet_ms.sim.furniture import build_chest_of_drawers
from polarnet_ms.sim.hand import HORIZONTAL_GRASP
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

OPTIONS = ("bottom", "middle", "top")  # the chest's drawers (joints) 0, 1, 2
TEMPLATES = ("open the {drawer} drawer", "grip the {drawer} handle and pull the {drawer} drawer open",
             "slide the {drawer} drawer open")


@register_task("open_drawer")
class OpenDrawer(RLBenchEnv):
    variations = Variations.product(TEMPLATES, drawer=OPTIONS)
    base_rotation_bounds = (-np.pi / 8, np.pi / 8)
    task_bounds = ((-0.2, 0.2), (-0.2, 0.45))  # the chest plus the pulled-out drawer

    def load_task(self):
        self.chest = build_chest_of_drawers(self.scene)

    def init_episode(self, values, rng):
        self.drawer = OPTIONS.index(values.drawer)  # the drawer's joint
        self.chest.articulation.set_root_pose(self.task_pose)
        self.chest.articulation.set_qpos(np.zeros(3))
        return JointMoved(self.chest.articulation, self.drawer, 0.15)

    def expert(self):
        handle = self.chest.handle_pose(self.drawer)
        grasp = sapien.Pose(p=handle.p, q=(self.task_pose * HORIZONTAL_GRASP).q)
        out_y = self.task_pose.to_transformation_matrix()[:3, 1]  # the task's +y in the world
        chest = self.chest.articulation.name  # every pose is rigid in the chest's frame (its root is the task's)
        yield Waypoint(sapien.Pose(grasp.p + 0.087 * out_y, grasp.q), gripper=1.0, name="pre_grasp", anchor=chest)
        yield Waypoint(grasp, gripper=0.0, name="grasp", anchor=chest)
        yield Waypoint(sapien.Pose(grasp.p + 0.237 * out_y, grasp.q), ignore_collisions=True, linear=True,
                       name="pull", anchor=chest)
