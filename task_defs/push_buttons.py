"""push_buttons — push 1 to 3 coloured buttons in a given order.

Variations (50, RLBench order): colours = RLBench's list without red and lime (18 entries);
``perms = itertools.permutations(colours, 3)``; variation i pushes ``perms[i // 3][:1 + i % 3]``.
Randomisation: the 3 buttons are sampled on a 0.516 x 0.678 m boundary (min distance 0.1 m,
yaw +-pi); buttons beyond the n targets get random distinct colours not among the targets; caps
are red; whole-task yaw +-pi. The square base looks the same turned by 90 deg, so each button's
frame is then taken as the one of its four whose x axis is nearest the direction from the three
buttons' centroid to the first target (:func:`layout_yaw`): the scene is unchanged, and its frame
is the one its visible layout fixes.
Scene: each button is a 0.10 x 0.10 x 0.021 m coloured base with a 5.6 cm round cap on a spring
(prismatic joint, -7 mm .. +3 mm, resting at +3 mm).
Success: each target cap pushed more than 1 mm from its start, credited in order (ordered set).
Expert, per target button, both waypoints rigid in that button's frame (anchor ``button_<k>``): 8.3 cm
above the button with the fingers nearly closed (close_gripper(0.1), ignore_collisions); press down
until the fingertips are 1.6 cm above the table (ignore_collisions) — RLBench's tip height; our TCP
stops 9.5 mm above the fingertips. The hand is top-down with its +x (the wrist camera's side) along
the button's x, the fingers along its y, in every scene: no choice in the robot's frame. A placement
with a waypoint out of reach is re-drawn (none of seeds 2000-2029 needed it).
"""

import itertools

import numpy as np

from polarnet_ms.sim.base_env import RLBenchEnv, register_task
from polarnet_ms.sim.builders import Button, build_button, set_color
from polarnet_ms.sim.colors import COLORS
from polarnet_ms.sim.conditions import ConditionSet, JointMoved
from polarnet_ms.sim.hand import FINGERTIP_BEYOND_TCP, TOP_DOWN
from polarnet_ms.sim.poses import about_z, task_local
from polarnet_ms.sim.spawn import SpawnBoundary
from polarnet_ms.sim.variations import Variations
from polarnet_ms.sim.waypoints import Waypoint

BUTTON_COLORS = [c for c in COLORS if c[0] not in ("red", "lime")]
PERMUTATIONS = list(itertools.permutations(range(len(BUTTON_COLORS)), 3))
N_BUTTONS = 3
# The hand's yaw in a button's frame: TOP_DOWN turned by pi, so the hand's +x (the wrist camera's side)
# is the button's +x and the fingers close along the button's y.
PRESS_YAW = np.pi
ABOVE_Z, PRESS_Z = 0.083, 0.016 + FINGERTIP_BEYOND_TCP   # TCP heights above the button's bottom (m)


def layout_yaw(yaw: float, xy, centroid, first) -> float:
    """The yaw among ``yaw + k pi/2`` (the square base looks the same turned by a quarter turn) whose
    x axis is nearest the direction from the buttons' ``centroid`` to the ``first`` target (all in the
    task frame): the button's frame as its visible layout fixes it."""
    d = np.asarray(first, dtype=np.float64) - np.asarray(centroid, dtype=np.float64)
    reference = float(np.arctan2(d[1], d[0]))
    return float(yaw + np.pi / 2 * np.round((reference - yaw) / (np.pi / 2)))


# RLBench's 50 variations: i pushes the first 1 + i % 3 colours of permutation i // 3, in order.
SEQUENCES = [tuple(BUTTON_COLORS[k] for k in PERMUTATIONS[i // 3][: 1 + i % 3]) for i in range(50)]


def _in_turn(verb: str):
    """The template "<verb> the A button, then <verb> the B button, ..." over the sequence ``buttons``."""
    return lambda values: ", then ".join(f"{verb} the {c} button" for c in values.buttons)


def _by_base(values) -> str:
    first, *rest = values.buttons
    return f"push down the button with the {first} base" + "".join(f", then the {c} one" for c in rest)


TEMPLATES = (_in_turn("push"), _in_turn("press"), _by_base)


@register_task("push_buttons")
class PushButtons(RLBenchEnv):
    variations = Variations.listed(TEMPLATES, ["buttons"], [(sequence,) for sequence in SEQUENCES])
    task_bounds = ((-0.258, 0.258), (-0.339, 0.339))  # the button boundary

    def load_task(self):
        self.buttons = [build_button(self.scene, f"button_{k}") for k in range(N_BUTTONS)]

    def init_episode(self, values, rng):
        chosen = [BUTTON_COLORS.index(c) for c in values.buttons]  # indices into BUTTON_COLORS, in order
        spare = [i for i in range(len(BUTTON_COLORS)) if i not in chosen]
        colours = chosen + list(rng.choice(spare, size=N_BUTTONS - len(chosen), replace=False))
        boundary = SpawnBoundary(centre=(0.0, 0.0), half_size=(0.258, 0.339))
        drawn = [boundary.sample(rng, (0.05, 0.05), min_distance=0.1) for _ in self.buttons]
        centroid = np.mean([xy for xy, _ in drawn], axis=0)
        for button, colour, (xy, yaw) in zip(self.buttons, colours, drawn):
            yaw = layout_yaw(yaw, xy, centroid, drawn[0][0])
            button.articulation.set_root_pose(task_local(self.task_pose, (xy[0], xy[1], 0.0), yaw))
            button.articulation.set_qpos(np.array([Button.REST]))
            set_color(button.base, BUTTON_COLORS[colour][1])
        self.n_targets = len(chosen)
        return ConditionSet([JointMoved(self.buttons[k].articulation, 0, 0.001) for k in range(len(chosen))],
                            order_matters=True)

    def expert(self):
        for button in self.buttons[: self.n_targets]:
            frame, name = button.articulation.pose.sp, button.articulation.name
            yield Waypoint(frame * about_z(PRESS_YAW, [0, 0, ABOVE_Z]) * TOP_DOWN, gripper=0.1,
                           ignore_collisions=True, name="above", anchor=name)
            yield Waypoint(frame * about_z(PRESS_YAW, [0, 0, PRESS_Z]) * TOP_DOWN, ignore_collisions=True,
                           name="press", anchor=name)
