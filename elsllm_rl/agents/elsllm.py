"""ELSLLM: CNN(o_t) ⊕ frozen KEBSE belief h_t → actor-critic."""
from __future__ import annotations

from torchrl.envs import EnvBase, Transform

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic
from elsllm_rl.transforms.belief import BeliefTransform

__all__ = ["build", "env_transforms"]


def env_transforms(cfg, **options) -> list[Transform]:
    """The frozen belief of ``concat(onehot(a_{t-1}), o_t)`` tokens (the paper's KEBSE);
    ``options``: further :class:`~elsllm_rl.transforms.BeliefTransform` options (the controls')."""
    return [
        BeliefTransform(
            lm=cfg.lm,
            beta=cfg.beta,
            window=cfg.window,
            layer=getattr(cfg, "lm_layer", -1),
            in_keys=["token"],
            out_keys=["belief"],
            jlp_scale=cfg.jlp_scale,
            similarity=cfg.similarity,
            seed=cfg.kebse_seed,
            start_cache=cfg.belief_start_cache,
            lm_dtype=cfg.lm_dtype,
            device=getattr(cfg, "device", None),
            **options,
        )
    ]


def build(env: EnvBase, cfg) -> ActorCritic:
    return build_actor_critic(env, belief_key="belief", features=cfg.features, encoder_kind=cfg.encoder,
                              heads=cfg.heads)
