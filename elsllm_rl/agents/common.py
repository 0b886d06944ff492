"""Pieces every agent shares: the feature trunk, the actor and critic heads."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator

from elsllm_rl.modules.encoders import ObservationEncoder

__all__ = ["ActorCritic", "Concat", "FeatureNet", "build_actor_critic", "observation_bounds"]


class FeatureNet(nn.Module):
    """``encoder(o_t)``, concatenated with the extra inputs (the belief) when given."""

    def __init__(self, encoder: ObservationEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, observation: torch.Tensor, *extra: torch.Tensor) -> torch.Tensor:
        features = self.encoder(observation)
        if not extra:
            return features
        return torch.cat([features, *extra], dim=-1)


class Concat(nn.Module):
    """Concatenate its inputs along the last dimension (a skip connection around a memory)."""

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.cat(inputs, dim=-1)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def actor_head(in_features: int, num_actions: int, hidden: int = 128) -> nn.Module:
    """HELM's actor: Linear, LayerNorm, ReLU, Linear to the logits (small final init)."""
    return nn.Sequential(
        _orthogonal(nn.Linear(in_features, hidden), 2**0.5), nn.LayerNorm(hidden), nn.ReLU(),
        _orthogonal(nn.Linear(hidden, num_actions), 0.01),
    )


def critic_head(in_features: int, hidden: int = 512) -> nn.Module:
    """HELM's critic: Linear, ReLU, Linear to the value."""
    return nn.Sequential(
        _orthogonal(nn.Linear(in_features, hidden), 2**0.5), nn.ReLU(), _orthogonal(nn.Linear(hidden, 1), 1.0)
    )


def observation_bounds(env: EnvBase, key="observation"):
    """``(shape, low, high)`` of one env's observation, from the env's spec."""
    spec = env.observation_spec[key]
    batch = len(env.batch_size)
    shape = tuple(spec.shape[batch:])
    low, high = spec.space.low, spec.space.high
    while low.ndim > len(shape):
        low, high = low[0], high[0]
    return shape, low, high


@dataclass
class ActorCritic:
    """What an agent builder returns."""

    actor: ProbabilisticActor  # the policy the collector runs
    critic: TensorDictModule  # the value network GAE and the loss use
    operator: ActorValueOperator
    recurrent: bool = False
    #: a belief computed by the policy and trained through the LM (the ablations)
    memory: object | None = None
    #: what the collector runs (default: ``actor``); the ablations prepend the memory
    collect_policy: object | None = None

    @property
    def policy(self):
        return self.collect_policy if self.collect_policy is not None else self.actor

    def to(self, device: torch.device | str) -> ActorCritic:
        """Moves the actor-critic (and a memory trained through the LM) to ``device``."""
        self.operator.to(device)
        if self.memory is not None:
            self.memory.to(device)
        return self

    def trainable_parameters(self) -> list:
        params = list(self.operator.parameters())
        if self.memory is not None:
            params += [p for p in self.memory.parameters() if p.requires_grad]
        return params


def build_actor_critic(
    env: EnvBase,
    *,
    belief_key: str | None = None,
    belief_dim: int | None = None,
    features: int = 256,
    memory: TensorDictModule | None = None,
    memory_out_key: str | None = None,
    memory_skip: bool = False,
    actor_hidden: int = 128,
    critic_hidden: int = 512,
    encoder_kind: str = "auto",
) -> ActorCritic:
    """Encoder (⊕ belief) [→ memory] → actor and critic heads, as an ActorValueOperator.

    Args:
        env: the training env (its specs give the observation, belief and action sizes).
        belief_key: concatenate this entry (the frozen belief) with the CNN features.
        belief_dim: its width (default: read from the env's spec; the ablations compute
            the belief in the policy, so the env has no spec for it).
        features: CNN output width.
        memory: a recurrent module run on the features (LSTM-PPO), reading ``"features"``.
        memory_out_key: the memory's output key.
        memory_skip: the heads read ``concat(features, memory output)`` rather than the
            memory output alone, as ELSLLM's heads read ``concat(features, belief)``.
    """
    shape, low, high = observation_bounds(env)
    encoder = ObservationEncoder(shape, low, high, features=features, kind=encoder_kind)
    in_keys = ["observation"] + ([belief_key] if belief_key else [])
    width = features
    if belief_key:
        width += belief_dim if belief_dim is not None else int(env.observation_spec[belief_key].shape[-1])
    trunk = TensorDictModule(FeatureNet(encoder), in_keys=in_keys, out_keys=["features"])
    head_key = "features"
    if memory is not None:
        trunk = TensorDictSequential(trunk, memory)
        head_key = memory_out_key
        memory_width = int(memory.lstm.hidden_size) if hasattr(memory, "lstm") else width
        width = width + memory_width if memory_skip else memory_width
        if memory_skip:
            skip = TensorDictModule(Concat(), in_keys=["features", memory_out_key], out_keys=["head_input"])
            trunk = TensorDictSequential(trunk, skip)
            head_key = "head_input"
    action_spec = env.full_action_spec[env.action_key]
    n_actions = int(action_spec.space.n)
    policy_head = ProbabilisticActor(
        TensorDictModule(actor_head(width, n_actions, actor_hidden), in_keys=[head_key], out_keys=["logits"]),
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        spec=action_spec,
    )
    value_head = ValueOperator(critic_head(width, critic_hidden), in_keys=[head_key])
    operator = ActorValueOperator(trunk, policy_head, value_head)
    return ActorCritic(
        actor=operator.get_policy_operator(),
        critic=operator.get_value_operator(),
        operator=operator,
        recurrent=memory is not None,
    )
