"""Training: configuration, the PPO loop, checkpoints."""
from __future__ import annotations

from elsllm_rl.training.checkpoint import ConfigMismatchError, load_checkpoint, save_checkpoint
from elsllm_rl.training.config import load_config
from elsllm_rl.training.ppo_loop import METRIC_COLUMNS, make_training_env, train

__all__ = [
    "ConfigMismatchError",
    "METRIC_COLUMNS",
    "load_checkpoint",
    "load_config",
    "make_training_env",
    "save_checkpoint",
    "train",
]
