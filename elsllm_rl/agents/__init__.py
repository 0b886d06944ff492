"""Agents: ELSLLM, PPO, LSTM-PPO and HELM, each a builder of env transforms and an actor-critic."""
from __future__ import annotations

from elsllm_rl.agents.registry import AGENTS, AgentSpec, get_agent

__all__ = ["AGENTS", "AgentSpec", "get_agent"]
