"""Evaluation of trained runs: the agent rebuilt from its checkpoint, its episodes and GIF,
and its critic's value error."""
from __future__ import annotations

from elsllm_rl.evaluation.rollouts import envs_for_episodes, record_episode, run_episodes
from elsllm_rl.evaluation.trained_agent import TrainedAgent, load_trained_agent
from elsllm_rl.evaluation.value_error import value_errors

__all__ = ["TrainedAgent", "envs_for_episodes", "load_trained_agent", "record_episode", "run_episodes",
           "value_errors"]
