"""What pre-training buys: two controls of ELSLLM that differ from it in one thing each.

- ``elsllm_random_lm``: ELSLLM exactly, with the frozen LM's weights re-initialised by the
  model's own initialisation under a fixed seed (``random_lm_seed``): the same architecture,
  the same JLP, and the retrieval over the same pre-trained vocabulary embeddings, so the LM
  reads exactly the tokens ELSLLM's reads; only the weights that process them are not
  pre-trained. (Retrieving over the random model's own vocabulary would change the inputs
  too, and the comparison would no longer isolate pre-training.)
- ``elsllm_zero_belief``: ELSLLM's actor-critic with the belief replaced by zeros
  (:class:`~elsllm_rl.transforms.ZeroBelief`): the same shape and width, no memory. No LM runs.

Both take ELSLLM's tuned settings (``same_as: elsllm`` in ``tuned.yaml``).
"""
from __future__ import annotations

from torchrl.envs import EnvBase, Transform

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic
from elsllm_rl.agents.elsllm import env_transforms as elsllm_transforms
from elsllm_rl.modules.lm.loading import load_hf_model
from elsllm_rl.transforms import ZeroBelief

__all__ = ["build", "random_lm_transforms", "zero_belief_transforms"]


def random_lm_transforms(cfg) -> list[Transform]:
    """ELSLLM's belief transform with ``random_weights=cfg.random_lm_seed``."""
    return elsllm_transforms(cfg, random_weights=cfg.random_lm_seed)


def zero_belief_transforms(cfg) -> list[Transform]:
    """A zero belief as wide as the LM's hidden state (the LM's config is read; it never runs)."""
    return [ZeroBelief(width=int(load_hf_model(cfg.lm).config.hidden_size))]


def build(env: EnvBase, cfg) -> ActorCritic:
    """ELSLLM's actor-critic: CNN(o_t) ⊕ belief -> actor, critic."""
    return build_actor_critic(env, belief_key="belief", features=cfg.features, encoder_kind=cfg.encoder,
                              heads=cfg.heads)
