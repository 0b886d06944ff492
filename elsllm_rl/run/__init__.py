"""A run: its configuration (shipped YAML, resolved once), directory, checkpoint, metrics and summary."""
from __future__ import annotations

from elsllm_rl.run.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from elsllm_rl.run.config import (
    RUN_ONLY_KEYS,
    ConfigMismatchError,
    check_overrides,
    config_dir,
    default_config,
    load_config,
    read_yaml,
)
from elsllm_rl.run.curves import agent_name, plot_runs
from elsllm_rl.run.episodes import EpisodeLog, finished_episodes, run_episodes
from elsllm_rl.run.metrics import METRIC_COLUMNS, read_metrics
from elsllm_rl.run.run_dir import RunDir, run_name

__all__ = [
    "CHECKPOINT_NAME", "METRIC_COLUMNS", "RUN_ONLY_KEYS", "ConfigMismatchError", "EpisodeLog", "RunDir", "agent_name",
    "check_overrides", "config_dir", "default_config", "finished_episodes", "load_checkpoint", "load_config",
    "plot_runs", "read_metrics", "read_yaml", "run_episodes", "run_name", "save_checkpoint",
]
