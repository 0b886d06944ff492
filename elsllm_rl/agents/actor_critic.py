"""The actor-critic every PPO agent trains: the feature trunk, the actor and critic heads."""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import ActorValueOperator, LSTMModule, ProbabilisticActor, ValueOperator

from elsllm_rl.agents.base import PPOHooks
from elsllm_rl.modules.encoders import ObservationEncoder

__all__ = [
    "HEADS",
    "ActorCritic",
    "Concat",
    "FeatureNet",
    "actor_head",
    "build_actor_critic",
    "critic_head",
    "fit_policy_state",
    "observation_bounds",
]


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
    """Concatenate its inputs along the last dimension (a skip connection around the LSTM)."""

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.cat(inputs, dim=-1)


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


#: the heads ``heads=`` picks: HELM's (the default) or SB3's ``MlpPolicy`` / ``MlpLstmPolicy``
HEADS = ("helm", "sb3")


def actor_head(in_features: int, num_actions: int, hidden: int = 128, kind: str = "helm") -> nn.Module:
    """The actor, orthogonally initialised (gain sqrt(2), 0.01 on the logits).

    ``kind="helm"``: HELM's Linear, LayerNorm, ReLU, Linear to the logits; ``"sb3"``:
    SB3's ``net_arch=dict(pi=[64, 64])`` with tanh, then its ``action_net`` (``hidden`` unused).
    """
    if kind == "sb3":
        return nn.Sequential(
            _orthogonal(nn.Linear(in_features, 64), 2**0.5), nn.Tanh(),
            _orthogonal(nn.Linear(64, 64), 2**0.5), nn.Tanh(),
            _orthogonal(nn.Linear(64, num_actions), 0.01),
        )
    return nn.Sequential(
        _orthogonal(nn.Linear(in_features, hidden), 2**0.5),
        nn.LayerNorm(hidden),
        nn.ReLU(),
        _orthogonal(nn.Linear(hidden, num_actions), 0.01),
    )


def critic_head(in_features: int, hidden: int = 512, kind: str = "helm") -> nn.Module:
    """The critic, orthogonally initialised (gain sqrt(2), 1 on the value).

    ``kind="helm"``: HELM's Linear, ReLU, Linear to the value; ``"sb3"``: SB3's
    ``net_arch=dict(vf=[64, 64])`` with tanh, then its ``value_net`` (``hidden`` unused).
    """
    if kind == "sb3":
        return nn.Sequential(
            _orthogonal(nn.Linear(in_features, 64), 2**0.5), nn.Tanh(),
            _orthogonal(nn.Linear(64, 64), 2**0.5), nn.Tanh(),
            _orthogonal(nn.Linear(64, 1), 1.0),
        )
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
    """A PPO agent's networks (a :class:`~elsllm_rl.agents.base.TrainableAgent`).

    Attributes:
        actor: the policy operator (trunk and actor head).
        critic: the value operator GAE and the loss use (trunk and critic head).
        operator: both, sharing the trunk.
        trunk: the shared part, run once per minibatch before the loss's heads.
        recurrent: the trunk (or each head) holds an LSTM (run in recurrent mode over
            sequences).
        hooks: the learner hooks of a belief trained in the policy (the ablations);
            the default does nothing.
        critic_in_collection: the critic holds state of its own (its own LSTM), so the
            collector runs the whole operator to step it, not the actor alone.
    """

    actor: ProbabilisticActor
    critic: TensorDictModule
    operator: ActorValueOperator
    trunk: TensorDictModuleBase
    recurrent: bool = False
    hooks: PPOHooks = field(default_factory=PPOHooks)
    critic_in_collection: bool = False

    @property
    def collect_module(self) -> TensorDictModuleBase:
        """What the collector's workers run: the actor, or the whole operator where the
        critic keeps a recurrent state of its own that collection must step."""
        return self.operator if self.critic_in_collection else self.actor

    @property
    def policy(self) -> TensorDictModuleBase:
        """What the collector runs."""
        return self.hooks.collect_policy(self.collect_module)

    @property
    def value_policy(self) -> TensorDictModuleBase:
        """The policy with the critic: acts as :attr:`policy` and writes ``state_value``."""
        return self.hooks.value_policy(self.operator)

    @property
    def sequence_minibatches(self) -> bool:
        """PPO's minibatches are whole env sequences (an LSTM, or a belief trained in the policy)."""
        return bool(self.recurrent or self.hooks.sequence_minibatches)

    def evaluation_policy(self) -> TensorDictModuleBase:
        self.value_policy.eval()
        return self.policy.eval()

    def to(self, device: torch.device | str) -> ActorCritic:
        """Moves the actor-critic (and a belief trained in the policy) to ``device``."""
        self.operator.to(device)
        self.hooks.to(device)
        return self

    def trainable_parameters(self) -> list:
        return list(self.operator.parameters()) + self.hooks.parameters()

    def state_dict(self) -> dict:
        return {"policy": self.operator.state_dict(), "trained_belief": self.hooks.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.operator.load_state_dict(fit_policy_state(state["policy"], self.operator.state_dict().keys()))
        # "memory": the key of checkpoints written before the trained belief had its own name
        self.hooks.load_state_dict(state.get("trained_belief", state.get("memory")))


#: where LSTM-PPO's trunk with the skip connection (encoder, LSTM, concat) kept its encoder and
#: LSTM in checkpoints written before ``lstm_shared`` (a287d06): one sequence deeper than now
_NESTED_TRUNK, _FLAT_TRUNK = "module.0.module.0.module.", "module.0.module."


def fit_policy_state(state: dict, expected: Iterable[str]) -> dict:
    """A checkpoint's policy weights under the names of the network that loads them.

    A checkpoint whose names are the network's comes back as it is. One written before the
    ``lstm_shared`` option (a287d06) by LSTM-PPO with its skip connection (the default) nested
    the encoder and the LSTM one sequence deeper (``module.0.module.0.module.<i>.`` where the
    network now has ``module.0.module.<i>.``): the same weights in the same order, so it is
    renamed and the run resumes (the optimizer's state follows the parameters' order, which is
    unchanged). Anything else that does not fit is a ``ValueError`` naming the differing keys.

    Args:
        state: the checkpoint's ``"policy"`` entry, an ``ActorValueOperator`` state dict.
        expected: the loading network's state-dict keys.

    Examples:
        >>> import torch
        >>> old = {"module.0.module.0.module.0.module.encoder.w": torch.zeros(1),
        ...        "module.0.module.0.module.1.lstm.w": torch.ones(1)}
        >>> sorted(fit_policy_state(old, ["module.0.module.0.module.encoder.w", "module.0.module.1.lstm.w"]))
        ['module.0.module.0.module.encoder.w', 'module.0.module.1.lstm.w']
        >>> fit_policy_state(old, ["module.1.w"])
        Traceback (most recent call last):
        ...
        ValueError: the checkpoint's policy does not fit this network ...
    """
    expected = set(expected)
    if set(state) == expected:
        return state
    renamed = {_FLAT_TRUNK + k[len(_NESTED_TRUNK):] if k.startswith(_NESTED_TRUNK) else k: v for k, v in state.items()}
    if set(renamed) == expected and len(renamed) == len(state):
        return renamed
    missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
    raise ValueError(
        f"the checkpoint's policy does not fit this network ({len(missing)} keys missing, e.g. {missing[:3]}; "
        f"{len(unexpected)} unexpected, e.g. {unexpected[:3]}): it was written by another agent or network "
        "layout (agent, encoder, heads, lstm_shared, lstm_skip, features) than its config now builds"
    )


def build_actor_critic(
    env: EnvBase,
    *,
    belief_key: str | None = None,
    belief_dim: int | None = None,
    features: int = 256,
    recurrent: Callable[[int, str], LSTMModule] | None = None,
    recurrent_shared: bool = True,
    recurrent_skip: bool = False,
    actor_hidden: int = 128,
    critic_hidden: int = 512,
    encoder_kind: str = "auto",
    heads: str = "helm",
    hooks: PPOHooks | None = None,
) -> ActorCritic:
    """Encoder (⊕ belief) [→ LSTM] → actor and critic heads, as an ActorValueOperator.

    Args:
        env: the training env (its specs give the observation, belief and action sizes).
        belief_key: concatenate this entry (the frozen belief) with the CNN features.
        belief_dim: its width (default: read from the env's spec; the ablations compute
            the belief in the policy, so the env has no spec for it).
        features: CNN output width.
        recurrent: LSTM-PPO's LSTM: ``recurrent(input_width, role)`` gives an
            ``LSTMModule`` reading ``"features"``, ``role`` being ``"shared"``, or
            ``"actor"`` and ``"critic"`` (each with recurrent-state keys of its own).
        recurrent_shared: one LSTM in the trunk, shared by the two heads, or one in each
            head (SB3-contrib RecurrentPPO's default); the collector then runs the whole
            operator so that the critic's LSTM is stepped too.
        recurrent_skip: the heads read ``concat(features, LSTM output)`` rather than the
            LSTM output alone, as ELSLLM's heads read ``concat(features, belief)``.
        heads: ``"helm"`` or ``"sb3"`` (see :func:`actor_head`, :func:`critic_head`).
        hooks: the learner hooks of a belief the policy computes and trains (the ablations).
    """
    shape, low, high = observation_bounds(env)
    encoder = ObservationEncoder(shape, low, high, features=features, kind=encoder_kind)
    in_keys = ["observation"] + ([belief_key] if belief_key else [])
    width = encoder.features
    if belief_key:
        width += belief_dim if belief_dim is not None else int(env.observation_spec[belief_key].shape[-1])
    trunk = TensorDictModule(FeatureNet(encoder), in_keys=in_keys, out_keys=["features"])

    def through_lstm(role: str) -> tuple[list[TensorDictModuleBase], str, int]:
        lstm = recurrent(width, role)
        out = lstm.out_keys[0]
        hidden = int(lstm.lstm.hidden_size)
        if not recurrent_skip:
            return [lstm], out, hidden
        key = "head_input" if role == "shared" else f"head_input_{role}"
        return [lstm, TensorDictModule(Concat(), in_keys=["features", out], out_keys=[key])], key, width + hidden

    actor_key = critic_key = "features"
    actor_width = critic_width = width
    actor_pre: list[TensorDictModuleBase] = []
    critic_pre: list[TensorDictModuleBase] = []
    if recurrent is not None and recurrent_shared:
        modules, actor_key, actor_width = through_lstm("shared")
        critic_key, critic_width = actor_key, actor_width
        trunk = TensorDictSequential(trunk, *modules)
    elif recurrent is not None:
        actor_pre, actor_key, actor_width = through_lstm("actor")
        critic_pre, critic_key, critic_width = through_lstm("critic")
    action_spec = env.full_action_spec[env.action_key]
    n_actions = int(action_spec.space.n)
    logits = TensorDictModule(actor_head(actor_width, n_actions, actor_hidden, heads), in_keys=[actor_key],
                              out_keys=["logits"])
    policy_head = ProbabilisticActor(
        TensorDictSequential(*actor_pre, logits) if actor_pre else logits,
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        spec=action_spec,
    )
    value = ValueOperator(critic_head(critic_width, critic_hidden, heads), in_keys=[critic_key])
    value_head = TensorDictSequential(*critic_pre, value) if critic_pre else value
    operator = ActorValueOperator(trunk, policy_head, value_head)
    return ActorCritic(
        actor=operator.get_policy_operator(),
        critic=operator.get_value_operator(),
        operator=operator,
        trunk=trunk,
        recurrent=recurrent is not None,
        hooks=hooks if hooks is not None else PPOHooks(),
        critic_in_collection=recurrent is not None and not recurrent_shared,
    )
