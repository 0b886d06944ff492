"""Agents: ELSLLM, PPO, LSTM-PPO, HELM, DTQN and the ablations, each an :class:`Agent`:
its env transforms, the network it trains, its training loop and its configuration rules."""
from __future__ import annotations

from elsllm_rl.agents.base import Agent, PPOHooks, TrainableAgent
from elsllm_rl.agents.environment import make_agent_env, make_worker_env
from elsllm_rl.agents.registry import AGENTS, get_agent

__all__ = ["AGENTS", "Agent", "PPOHooks", "TrainableAgent", "get_agent", "make_agent_env", "make_worker_env"]
