"""Episode figures, the final-window summary, sample efficiency, run cost and training-curve plots."""
from __future__ import annotations

from elsllm_rl.evaluation.episodes import EpisodeLog, finished_episodes
from elsllm_rl.evaluation.plots import plot_runs, read_metrics
from elsllm_rl.evaluation.run_cost import training_seconds
from elsllm_rl.evaluation.sample_efficiency import frames_to_return, return_auc

__all__ = ["EpisodeLog", "finished_episodes", "frames_to_return", "plot_runs", "read_metrics", "return_auc",
           "training_seconds"]
