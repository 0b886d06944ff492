"""Training: configuration, the PPO and DTQN loops, the dispatcher, checkpoints."""
from __future__ import annotations

from elsllm_rl.training.checkpoint import (
    ConfigMismatchError,
    load_checkpoint,
    save_checkpoint,
)
from elsllm_rl.training.config import load_config
from elsllm_rl.training.dispatch import LOOPS, train
from elsllm_rl.training.run_files import METRIC_COLUMNS
from elsllm_rl.training.training_env import make_training_env

__all__ = [
    "ConfigMismatchError",
    "LOOPS",
    "METRIC_COLUMNS",
    "load_checkpoint",
    "load_config",
    "make_training_env",
    "save_checkpoint",
    "train",
]
