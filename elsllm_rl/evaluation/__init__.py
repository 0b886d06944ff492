"""Episode figures, the final-window summary and training-curve plots."""
from __future__ import annotations

from elsllm_rl.evaluation.episodes import EpisodeLog, finished_episodes
from elsllm_rl.evaluation.plots import plot_runs, read_metrics

__all__ = ["EpisodeLog", "finished_episodes", "plot_runs", "read_metrics"]
