"""The RLBench task suite as ManiSkill environments, and the registry other tools use.

``TASKS`` maps RLBench task names to env ids; importing this package registers the envs (and
configures the renderer). ``python -m mani_skill.trajectory.replay_trajectory`` finds them through
the env id ``task_defs:<EnvId>`` stored in datasets. :func:`make` builds a task's env with the
settings demos and evaluation use (:data:`ENV_KWARGS`).
"""

from __future__ import annotations

import polarnet_ms.sim  # noqa: F401  (renderer bootstrap before any env is built)

from .close_jar import CloseJar
from .insert_onto_square_peg import InsertOntoSquarePeg
from .light_bulb_in import LightBulbIn
from .meat_off_grill import MeatOffGrill
from .open_drawer import OpenDrawer
from .place_cups import PlaceCups
from .place_shape_in_shape_sorter import PlaceShapeInShapeSorter
from .place_wine_at_rack_location import PlaceWineAtRackLocation
from .push_buttons import PushButtons
from .put_groceries_in_cupboard import PutGroceriesInCupboard
from .put_item_in_drawer import PutItemInDrawer
from .put_money_in_safe import PutMoneyInSafe
from .reach_and_drag import ReachAndDrag
from .slide_block_to_color_target import SlideBlockToColorTarget
from .stack_blocks import StackBlocks
from .stack_cups import StackCups
from .sweep_to_dustpan_of_size import SweepToDustpanOfSize
from .turn_tap import TurnTap

_CLASSES = {cls.task_name: cls for cls in (
    OpenDrawer,
    PushButtons,
    SlideBlockToColorTarget,
    SweepToDustpanOfSize,
    MeatOffGrill,
    TurnTap,
    PutItemInDrawer,
    CloseJar,
    LightBulbIn,
    ReachAndDrag,
    StackBlocks,
    StackCups,
    PlaceCups,
    PutMoneyInSafe,
    PlaceWineAtRackLocation,
    PutGroceriesInCupboard,
    PlaceShapeInShapeSorter,
    InsertOntoSquarePeg,
)}
TASKS: dict[str, str] = {name: cls.env_id for name, cls in _CLASSES.items()}
# The env settings demos are recorded and policies evaluated with (stored with each dataset).
ENV_KWARGS = dict(obs_mode="state", control_mode="pd_joint_pos", sim_backend="physx_cpu",
                  robot_uids="panda_lowpoly", reward_mode="sparse")


class UnknownTaskError(KeyError):
    def __str__(self) -> str:
        return f"unknown task {self.args[0]!r}; available: {', '.join(sorted(TASKS))}"


def task_class(name: str):
    if name not in _CLASSES:
        raise UnknownTaskError(name)
    return _CLASSES[name]


def select(spec: str) -> list[str]:
    """Task names from a command-line list: ``"all"`` or comma-separated names (each checked)."""
    names = sorted(TASKS) if spec == "all" else [t.strip() for t in spec.split(",") if t.strip()]
    for name in names:
        task_class(name)
    return names


def variation_count(name: str) -> int:
    return task_class(name).variation_count


def instructions(name: str, variation: int) -> list[str]:
    count = variation_count(name)
    if not 0 <= variation < count:
        raise ValueError(f"{name}: variation {variation} out of range 0..{count - 1}")
    return task_class(name).instructions(variation)


def env_id(name: str, importable: bool = False) -> str:
    """The gymnasium id; with ``importable`` the ``module:id`` form that imports this package first."""
    task_class(name)
    return f"task_defs:{TASKS[name]}" if importable else TASKS[name]


def make(task: str, **overrides):
    """``gym.make`` of ``task``'s env with :data:`ENV_KWARGS`, any of them replaced by ``overrides``."""
    import gymnasium as gym

    return gym.make(env_id(task), **ENV_KWARGS | overrides)
