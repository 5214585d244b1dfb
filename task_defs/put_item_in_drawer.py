"""put_item_in_drawer — open the bottom, middle or top drawer and put the block inside it.

Variations (3, RLBench order): 0 bottom, 1 middle, 2 top.
Randomisation: none inside the task; the whole task is placed with yaw in [-pi/8, pi/8].
Scene: open_drawer's chest of drawers (front facing the task's +y), its root at (0.025, -0.175)
in the task frame; a 4 cm cube (0.064 kg, pale blue (0.85, 0.85, 1.0)) on the chest's top at
(0.05, -0.15). One 0.30 x 0.30 x 0.075 m success box inside each drawer, moving with it.
Success: the block overlaps the chosen drawer's success box (RLBench ``DetectedCondition`` only;
no NothingGrasped).
Expert (11 waypoints, RLBench's): high above the chest; 8.7 cm in front of the handle; at the
handle, close; pull to 0.199 m in front of the closed handle (ignore_collisions), open; back off
to 0.312 m; high; 8.6 cm above the block; at the block (1.1 cm above its centre), close; lift;
high; above the open drawer at handle height + 3.8 cm, 5.9 cm behind its front panel, open.
Deviations: our handle stands 4.5 cm proud of the drawer's inner front face (RLBench's anchor
~1.6 cm), so the drop point is expressed relative to the front panel (RLBench's (0.025, 0.145)
lies 5.9 cm behind it) rather than to the handle. The chest top is 2 mm lower than RLBench's, so
the block rests at z 0.487 instead of 0.489. The top-down grasps close the fingers along the
task's x so the open fingers clear the drawer's front panel at the drop.
Frames: the block's three poses are fixed in its frame (anchor ``item``; it rests unturned in the
task frame, so the task-frame finger direction is its own), the others in the chest's (``chest``);
no choice depends on the robot or the world.
Grasping: RLBench attaches the grasped object to the gripper when the fingers close on it; here the
fingers hold it by friction alone (a real grasp, which can slip), as in every task of this suite.
"""

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.conditions import DetectedIn, Volume
from polarnet_ms.sim.furniture import build_chest_of_drawers
from polarnet_ms.sim.hand import HORIZONTAL_GRASP, TOP_DOWN
from polarnet_ms.sim.kitchen import build_box_item
from polarnet_ms.sim.poses import yaw_pose
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint
from task_defs.open_drawer import OPTIONS

CHEST_AT = sapien.Pose(p=[0.025, -0.175, 0.0])   # chest root in the task frame
CHEST_TOP = 0.087 + 0.38                          # legs + frame height (builders' defaults)
ITEM_SIZE = 0.04
ITEM_AT = np.array([0.05, -0.15, CHEST_TOP + ITEM_SIZE / 2])
HIGH = np.array([0.10, 0.145, 0.613])             # RLBench waypoints 0, 5, 9 (task frame)
DOWN_ALONG_X = yaw_pose([0, 0, 0], np.pi / 2) * TOP_DOWN   # top-down, fingers close along task x
# Success box in the drawer link frame (origin: back face of the front panel, +y out): centred
# 0.1785 m behind it (half the drawer depth), resting on the drawer floor (0.046 m below centre).
SUCCESS_LOCAL = sapien.Pose(p=[0.0, -0.1785, -0.046 + 0.0375])
SUCCESS_HALF = (0.15, 0.15, 0.0375)
PULL, BACK_OFF = 0.199, 0.312                     # m in front of the closed handle
DROP_BEHIND_FRONT, DROP_ABOVE_HANDLE = 0.059, 0.038

TEMPLATES = ("put the item in the {drawer} drawer", "put the block away in the {drawer} drawer",
             "open the {drawer} drawer and place the block inside of it", "leave the block in the {drawer} drawer")


@register_task("put_item_in_drawer")
class PutItemInDrawer(RLBenchEnv):
    variations = Variations.product(TEMPLATES, drawer=OPTIONS)
    base_rotation_bounds = (-np.pi / 8, np.pi / 8)
    task_bounds = ((-0.165, 0.215), (-0.365, 0.25))  # the chest plus the pulled-out drawer

    def load_task(self):
        self.chest = build_chest_of_drawers(self.scene)
        self.item = build_box_item(self.scene, "item", ITEM_SIZE, (0.85, 0.85, 1.0), mass=0.064)

    def init_episode(self, values, rng):
        self.drawer = OPTIONS.index(values.drawer)  # the drawer's joint
        self.chest.articulation.set_root_pose(self.task_pose * CHEST_AT)
        self.chest.articulation.set_qpos(np.zeros(3))
        self.item.set_pose(self.task_pose * sapien.Pose(p=ITEM_AT))
        self.item.set_linear_velocity(np.zeros(3))
        self.item.set_angular_velocity(np.zeros(3))
        drawer = self.chest.drawers[self.drawer]
        return DetectedIn(self.item, Volume(SUCCESS_LOCAL, half_size=SUCCESS_HALF, link=drawer))

    def graspable(self):
        return [self.item]

    def expert(self):
        task = self.task_pose
        out_y, up = task.to_transformation_matrix()[:3, 1], np.array([0.0, 0.0, 1.0])
        down = (task * DOWN_ALONG_X).q
        high = sapien.Pose((task * sapien.Pose(p=HIGH)).p, down)
        handle = self.chest.handle_pose(self.drawer).p
        horizontal = (task * HORIZONTAL_GRASP).q
        # The drawer's front panel when pulled out to PULL (drawer link origin + PULL along +y).
        front = self.chest.drawers[self.drawer].pose.sp.p + PULL * out_y
        chest, item_name = self.chest.articulation.name, self.item.name
        yield Waypoint(high, name="high", anchor=chest)
        yield Waypoint(sapien.Pose(handle + 0.087 * out_y, horizontal), name="pre_handle", anchor=chest)
        yield Waypoint(sapien.Pose(handle, horizontal), gripper=0.0, name="grasp_handle", anchor=chest)
        yield Waypoint(sapien.Pose(handle + PULL * out_y, horizontal), gripper=1.0, ignore_collisions=True,
                       name="pull", anchor=chest)
        yield Waypoint(sapien.Pose(handle + BACK_OFF * out_y, horizontal), name="back_off", anchor=chest)
        yield Waypoint(high, name="high", anchor=chest)
        item = self.item.pose.sp.p
        yield Waypoint(sapien.Pose(item + 0.086 * up, down), name="above_item", anchor=item_name)
        yield Waypoint(sapien.Pose(item + 0.011 * up, down), gripper=0.0, name="grasp_item", anchor=item_name)
        yield Waypoint(sapien.Pose(item + 0.086 * up, down), name="lift", anchor=item_name)
        yield Waypoint(high, name="high", anchor=chest)
        drop = front - DROP_BEHIND_FRONT * out_y
        drop[2] = handle[2] + DROP_ABOVE_HANDLE
        yield Waypoint(sapien.Pose(drop, down), gripper=1.0, name="drop", anchor=chest)
