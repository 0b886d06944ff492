"""HELM (Paischer et al. 2022): observation-only tokens, cosine Hopfield retrieval, frozen LM.

It reuses the KEBSE modules with HELM's options: no action in the token, the JL-lemma
projection scale (std ``1/sqrt(d_emb)``), cosine similarity and its own ``beta``.
"""
from __future__ import annotations

from torchrl.envs import EnvBase, Transform

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic
from elsllm_rl.transforms.belief import BeliefTransform
from elsllm_rl.transforms.token import ActionObservationToken

__all__ = ["build", "env_transforms"]


def env_transforms(cfg) -> list[Transform]:
    return [
        ActionObservationToken(out_keys=["obs_token"], include_action=False),
        BeliefTransform(
            lm=cfg.lm,
            beta=cfg.helm_beta,
            window=cfg.window,
            layer=getattr(cfg, "lm_layer", -1),
            in_keys=["obs_token"],
            out_keys=["belief"],
            jlp_scale="jl",
            similarity="cosine",
            seed=cfg.kebse_seed,
            start_cache=cfg.belief_start_cache,
            lm_dtype=cfg.lm_dtype,
            device=getattr(cfg, "device", None),
        ),
    ]


def build(env: EnvBase, cfg) -> ActorCritic:
    return build_actor_critic(env, belief_key="belief", features=cfg.features, encoder_kind=cfg.encoder,
                              heads=cfg.heads)
