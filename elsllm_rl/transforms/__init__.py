"""Env-side transforms of the ELSLLM pipeline."""
from __future__ import annotations

from elsllm_rl.transforms.belief import BeliefTransform
from elsllm_rl.transforms.episode_statistics import EpisodeStatistics
from elsllm_rl.transforms.token import ActionObservationToken

__all__ = ["ActionObservationToken", "BeliefTransform", "EpisodeStatistics"]
