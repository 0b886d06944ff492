"""Statistics of finished runs: the bootstrap, across-task aggregates, sample efficiency,
run cost and the figures of a study."""
from __future__ import annotations

from elsllm_rl.analysis.aggregate import iqm, probability_of_improvement, stratified_bootstrap_ci
from elsllm_rl.analysis.run_cost import training_seconds
from elsllm_rl.analysis.sample_efficiency import frames_to_return, late_rise, return_auc
from elsllm_rl.analysis.statistics import bootstrap_ci, bootstrap_difference

__all__ = [
    "bootstrap_ci",
    "bootstrap_difference",
    "frames_to_return",
    "iqm",
    "late_rise",
    "probability_of_improvement",
    "return_auc",
    "stratified_bootstrap_ci",
    "training_seconds",
]
