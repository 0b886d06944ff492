"""DTQN: a transformer over the last K observations trained from scratch with Q-learning."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import Categorical
from torchrl.envs import CatFrames, EnvBase, Transform
from torchrl.modules import EGreedyModule, QValueModule

from elsllm_rl.agents.common import observation_bounds
from elsllm_rl.device import resolve_device
from elsllm_rl.modules.dtqn import DTQNContextActor, DTQNetwork, DTQNSequenceQ

__all__ = ["DTQNAgent", "build", "env_transforms"]


@dataclass
class DTQNAgent:
    net: DTQNetwork
    sequence_q: DTQNSequenceQ  # the learner's Q over replayed slices
    policy: TensorDictSequential  # acting: context -> Q -> argmax -> epsilon-greedy
    exploration: EGreedyModule


def env_transforms(cfg) -> list[Transform]:
    """The episode's last K observations, zero-padded before its start (TorchRL's CatFrames)."""
    return [
        CatFrames(N=cfg.dtqn_context, dim=-3, in_keys=["observation"], out_keys=["context"], padding="constant")
    ]


def build(env: EnvBase, cfg) -> DTQNAgent:
    shape, low, high = observation_bounds(env)
    # one env's action spec: the policy runs on any number of envs (collector workers too)
    n_actions = int(env.full_action_spec[env.action_key].space.n)
    device = resolve_device(getattr(cfg, "device", None))
    action_spec = Categorical(n_actions, dtype=torch.int64, device=device)
    net = DTQNetwork(
        shape, low, high, n_actions, context=cfg.dtqn_context, dim=cfg.dtqn_dim,
        layers=cfg.dtqn_layers, heads=cfg.dtqn_heads, obs_embed=cfg.dtqn_obs_embed, gating=cfg.dtqn_gating,
    ).to(device)
    # epsilon anneals over the learning frames (after the random prefill), so a short run
    # does not spend its whole schedule during the prefill; the training loop steps it
    # only past dtqn_prefill
    learning_frames = max(cfg.total_frames - cfg.dtqn_prefill, 1)
    exploration = EGreedyModule(
        action_spec,
        eps_init=cfg.dtqn_eps_start,
        eps_end=cfg.dtqn_eps_end,
        annealing_num_steps=max(1, int(cfg.dtqn_eps_fraction * learning_frames)),
    )
    policy = TensorDictSequential(
        DTQNContextActor(net),
        QValueModule(action_space="categorical"),
        exploration,
    ).to(device)
    return DTQNAgent(net=net, sequence_q=DTQNSequenceQ(net), policy=policy, exploration=exploration)
