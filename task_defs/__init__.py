"""The RLBench task suite as ManiSkill environments, and the registry other tools use.

Importing this package imports every task module in it, each of which registers its env with
``@register_task`` (and configures the renderer); ``TASKS`` maps their RLBench names to env ids.
``python -m mani_skill.trajectory.replay_trajectory`` finds them through the env id
``task_defs:<EnvId>`` stored in datasets. :func:`make` builds a task's env with the
settings demos and evaluation use (:data:`ENV_KWARGS`).
"""

from __future__ import annotations

import importlib
import pkgutil

import polarnet_ms.sim  # noqa: F401  (renderer bootstrap before any env is built)
from polarnet_ms.sim.base_env import TASK_CLASSES

for _module in pkgutil.iter_modules(__path__):  # each module registers its task (@register_task)
    importlib.import_module(f"{__name__}.{_module.name}")

# The suite: the tasks of this package's modules, name -> env id (a task registered later, e.g. a user's
# subclass, is known to task_class and the functions below but is not part of the suite).
TASKS: dict[str, str] = {name: cls.env_id for name, cls in sorted(TASK_CLASSES.items())}
# The env settings demos are recorded and policies evaluated with (stored with each dataset).
ENV_KWARGS = dict(obs_mode="state", control_mode="pd_joint_pos", sim_backend="physx_cpu",
                  robot_uids="panda_lowpoly", reward_mode="sparse")


class UnknownTaskError(KeyError):
    def __str__(self) -> str:
        return f"unknown task {self.args[0]!r}; available: {', '.join(sorted(TASK_CLASSES))}"


def task_class(name: str):
    if name not in TASK_CLASSES:
        raise UnknownTaskError(name)
    return TASK_CLASSES[name]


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
    env = task_class(name).env_id
    return f"task_defs:{env}" if importable else env


def make(task: str, **overrides):
    """``gym.make`` of ``task``'s env with :data:`ENV_KWARGS`, any of them replaced by ``overrides``."""
    import gymnasium as gym

    return gym.make(env_id(task), **ENV_KWARGS | overrides)
