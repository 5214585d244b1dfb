"""An example policy of one's own, written as a user would write it (docs/POLICIES.md).

It looks at the scene once, moves the open gripper half-way towards the middle of what stands on the
table (keeping its height and orientation), closes the gripper there, and stops. It solves no task:
it shows the interface. Run it through the evaluator unchanged:

    PYTHONPATH=docs/examples python -m eval.mtmv --ckpt my_policy:make_policy --tasks open_drawer --episodes 2
"""


from polarnet_ms.data.pointcloud import PointCloudConfig, crop_mask, merge_cameras


class HalfWayPolicy:
    needs_observation = True              # render a keystep (4 cameras) before every act()
    cameras = ("left_shoulder", "right_shoulder", "front")   # the wrist camera is not needed here

    def reset(self, env, task, instruction):
        """A new episode: the task's name and its instruction ("open the top drawer", ...)."""
        self.task, self.instruction = task, instruction

    def act(self, env, keystep, step):
        """keystep: camera frames + gripper state; step: 0, 1, ... -> 9 numbers, or None to stop."""
        if step == 2:
            return None                                   # done: the episode ends (reason agent_stopped)
        x, y, z, qx, qy, qz, qw = keystep.tcp_pose       # world frame, metres; quaternion xyzw
        if step == 0:
            xyz, _rgb = merge_cameras(keystep, self.cameras)                  # (P, 3) world metres, (P, 3) uint8
            scene = xyz[crop_mask(xyz, self.task, PointCloudConfig())]        # inside the workspace, off the table
            cx, cy = scene[:, :2].mean(axis=0)
            x, y = x + 0.5 * (cx - x), y + 0.5 * (cy - y)
            return [x, y, z, qx, qy, qz, qw, 1.0, 0.0]   # open gripper, collisions checked
        return [x, y, z, qx, qy, qz, qw, 0.0, 0.0]       # stay, close the gripper


def make_policy():
    """The factory `--ckpt my_policy:make_policy` names: called once per worker, with no arguments."""
    return HalfWayPolicy()
