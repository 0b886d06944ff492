"""PPO without memory: the same encoder and heads as ELSLLM, on o_t alone."""
from __future__ import annotations

from torchrl.envs import EnvBase, Transform

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic

__all__ = ["build", "env_transforms"]


def env_transforms(cfg) -> list[Transform]:
    return []


def build(env: EnvBase, cfg) -> ActorCritic:
    return build_actor_critic(env, features=cfg.features, encoder_kind=cfg.encoder, heads=cfg.heads)
