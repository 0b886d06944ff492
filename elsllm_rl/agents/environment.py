"""The env an agent acts in: ``make_env`` plus the agent's own env transforms."""
from __future__ import annotations

from types import SimpleNamespace

from torchrl.envs import EnvBase

from elsllm_rl.agents.registry import get_agent
from elsllm_rl.envs import make_env

__all__ = ["make_agent_env", "make_worker_env"]


def make_agent_env(cfg: dict, num_envs: int, seed: int) -> EnvBase:
    """``make_env`` plus the agent's env transforms (the frozen belief for ELSLLM and HELM,
    ``is_init`` and the recurrent-state primer for LSTM-PPO).

    Picklable through ``functools.partial``, so collector workers build their own env
    (and their own frozen LM).

    Examples:
        >>> from elsllm_rl.run import load_config
        >>> cfg = load_config(["agent=ppo", "env_options={obs_mode: symbolic}"])
        >>> env = make_agent_env(cfg, num_envs=2, seed=0)
        >>> env.batch_size
        torch.Size([2])
    """
    env = make_env(cfg["env"], num_envs=num_envs, seed=seed, **cfg["env_options"])
    for transform in get_agent(cfg["agent"]).env_transforms(SimpleNamespace(**cfg)):
        env.append_transform(transform)
    return env


def make_worker_env(cfg: dict, num_envs: int, seed: int) -> EnvBase:
    """:func:`make_agent_env` for a collector worker, which also seeds the worker's torch
    RNG with ``seed``: its policy samples actions from its own repeatable stream (a fresh
    process otherwise starts every worker from torch's one default seed).

    Examples:
        >>> from elsllm_rl.run import load_config
        >>> cfg = load_config(["agent=ppo", "env_options={obs_mode: symbolic}"])
        >>> make_worker_env(cfg, num_envs=2, seed=100).batch_size
        torch.Size([2])
    """
    import torch

    torch.manual_seed(seed)
    return make_agent_env(cfg, num_envs, seed)
