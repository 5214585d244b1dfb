"""An episode's random streams: every draw of an episode comes from its seed, each purpose from a stream of its own,
so that one purpose drawing more (IK restarts, a re-planned move) never shifts another's numbers.

The scene (placement, colours, the task's ``init_episode``) draws from ``numpy.random.default_rng(seed)``; each
other purpose from ``default_rng([seed, stream])``, the stream numbers below. They fix the datasets and evaluation
results already written: never renumber one.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Stream(IntEnum):
    RESET_CHECK = 1          # IK restarts of the reset's reachability check (polarnet_ms.planning.feasibility)
    PLANNER = 2              # the executor's IK restarts and RRT-Connect samples
    VARIATION = 3            # the variation drawn when the reset names none
    CAMERA_PERTURBATION = 4  # the evaluator's static-camera perturbation
    INSTRUCTION = 5          # the evaluator's choice among the variation's instructions


def scene_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def stream_rng(seed: int, stream: Stream) -> np.random.Generator:
    return np.random.default_rng([seed, int(stream)])
