"""Env-side transforms of the ELSLLM pipeline."""
from __future__ import annotations

from elsllm_rl.transforms.belief import BeliefTransform
from elsllm_rl.transforms.episode_statistics import EpisodeStatistics
from elsllm_rl.transforms.token import ActionObservationToken
from elsllm_rl.transforms.zero_belief import ZeroBelief

__all__ = ["ActionObservationToken", "BeliefTransform", "EpisodeStatistics", "ZeroBelief"]
