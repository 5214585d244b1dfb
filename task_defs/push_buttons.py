"""push_buttons — push 1 to 3 coloured buttons in a given order.

Variations (50, RLBench order): colours = RLBench's list without red and lime (18 entries);
``perms = itertools.permutations(colours, 3)``; variation i pushes ``perms[i // 3][:1 + i % 3]``.
Randomisation: the 3 buttons are sampled on a 0.516 x 0.678 m boundary (min distance 0.1 m,
yaw +-pi); buttons beyond the n targets get random distinct colours not among the targets; caps
are red; whole-task yaw +-pi.
Scene: each button is a 0.10 x 0.10 x 0.021 m coloured base with a 5.6 cm round cap on a spring
(prismatic joint, -7 mm .. +3 mm, resting at +3 mm).
Success: each target cap pushed more than 1 mm from its start, credited in order (ordered set).
Expert, per target button: 8.3 cm above the button with the fingers nearly closed
(close_gripper(0.1), ignore_collisions); press down until the fingertips are 1.6 cm above the
table (ignore_collisions) — RLBench's tip height; our TCP stops 9.5 mm above the fingertips.
The hand keeps the task's yaw up to a half turn (the same two-finger hand), the one that keeps the
wrist joint centred: with the task's yaw alone, a far button could need joint 7 at its limit and the
next move swung the wrist through the previous button.
"""

import itertools

import numpy as np
import sapien

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import Button, build_button, set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, JointMoved
from polarnet_ms.sim.poses import task_local, wrist_centred_yaw, yaw_pose
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.waypoints import FINGERTIP_BEYOND_TCP, TOP_DOWN, Waypoint

BUTTON_COLORS = [c for c in COLORS if c[0] not in ("red", "lime")]
PERMUTATIONS = list(itertools.permutations(range(len(BUTTON_COLORS)), 3))
N_BUTTONS = 3


def targets(variation: int) -> list[int]:
    """Indices into BUTTON_COLORS of the buttons to push, in order."""
    return list(PERMUTATIONS[variation // 3][: 1 + variation % 3])


@register_task("PushButtons-v1")
class PushButtons(RLBenchEnv):
    task_name = "push_buttons"
    variation_count = 50
    task_bounds = ((-0.258, 0.258), (-0.339, 0.339))  # the button boundary

    def load_task(self):
        self.buttons = [build_button(self.scene, f"button_{k}") for k in range(N_BUTTONS)]

    @classmethod
    def instructions(cls, variation):
        names = [BUTTON_COLORS[i][0] for i in targets(variation)]
        push = f"push the {names[0]} button" + "".join(f", then push the {c} button" for c in names[1:])
        press = f"press the {names[0]} button" + "".join(f", then press the {c} button" for c in names[1:])
        base = f"push down the button with the {names[0]} base" + "".join(f", then the {c} one" for c in names[1:])
        return [push, press, base]

    def init_episode(self, variation, rng):
        chosen = targets(variation)
        spare = [i for i in range(len(BUTTON_COLORS)) if i not in chosen]
        colours = chosen + list(rng.choice(spare, size=N_BUTTONS - len(chosen), replace=False))
        boundary = SpawnBoundary(centre=(0.0, 0.0), half_size=(0.258, 0.339))
        for button, colour in zip(self.buttons, colours):
            xy, yaw = boundary.sample(rng, (0.05, 0.05), min_distance=0.1)
            button.articulation.set_root_pose(task_local(self.task_pose, (xy[0], xy[1], 0.0), yaw))
            button.articulation.set_qpos(np.array([Button.REST]))
            set_color(button.base, BUTTON_COLORS[colour][1])
        self.n_targets = len(chosen)
        return ConditionSet([JointMoved(self.buttons[k].articulation, 0, 0.001) for k in range(len(chosen))],
                            order_matters=True)

    def expert(self):
        task_yaw = 2 * np.arctan2(self.task_pose.q[3], self.task_pose.q[0])
        for button in self.buttons[: self.n_targets]:
            top = button.articulation.pose.sp.p
            orientation = (yaw_pose([0, 0, 0], wrist_centred_yaw(task_yaw, top)) * TOP_DOWN).q
            yield Waypoint(sapien.Pose(top + [0, 0, 0.083], orientation), gripper=0.1, ignore_collisions=True,
                           name="above")
            yield Waypoint(sapien.Pose(top + [0, 0, 0.016 + FINGERTIP_BEYOND_TCP], orientation),
                           ignore_collisions=True, name="press")
