"""Training PolarNet (``python -m polarnet_ms.train``): the run's config and presets (config.py), episode
windows and the step sampler (data.py), the loss and prediction errors (loss.py), the optimiser and schedule
(optim.py), checkpoints written, resumed and started from (checkpoints.py), DDP (distributed.py), the run
itself (loop.py) and the command line (cli.py)."""
from .config import PRESETS, TrainConfig, TrainError
from .loop import train

__all__ = ["PRESETS", "TrainConfig", "TrainError", "train"]
