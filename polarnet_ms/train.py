"""The training command: ``python -m polarnet_ms.train`` (``polarnet-train``; ``-h`` lists every flag).
The code is the package polarnet_ms/training/; this module is its entry point and names its command-level API."""

import sys

from .training.cli import cli, main, parse_args, parse_command
from .training.config import PRESETS, TrainConfig, TrainError
from .training.loop import train

__all__ = ["PRESETS", "TrainConfig", "TrainError", "cli", "main", "parse_args", "parse_command", "train"]

if __name__ == "__main__":
    sys.exit(cli())
