"""DTQN: a transformer over the last K observations trained from scratch with Q-learning."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Categorical
from torchrl.envs import CatFrames, EnvBase, Transform
from torchrl.modules import EGreedyModule, QValueModule

from elsllm_rl.agents.actor_critic import observation_bounds
from elsllm_rl.agents.base import one_process_only
from elsllm_rl.agents.dtqn_loss import DTQNLoss
from elsllm_rl.device import resolve_device
from elsllm_rl.modules.dtqn import DTQNContextActor, DTQNetwork, DTQNSequenceQ

__all__ = ["DTQNAgent", "build", "env_transforms", "validate"]

#: DTQN's rule: one gradient step per environment step, from one process
validate = one_process_only("dtqn", "updates once per environment step from one process")


@dataclass
class DTQNAgent:
    """DTQN's networks and its loss (a :class:`~elsllm_rl.agents.base.TrainableAgent`).

    Attributes:
        net: the transformer Q-network.
        sequence_q: the learner's Q over replayed slices.
        policy: acting: context -> Q -> argmax -> epsilon-greedy.
        exploration: the epsilon-greedy module (its schedule is stepped by the loop).
        loss: the Q-learning loss; it holds the trained parameters (shared with ``policy``)
            and the target network's.
        eps_end: the final epsilon (what evaluation explores with when sampling).
    """

    net: DTQNetwork
    sequence_q: DTQNSequenceQ
    policy: TensorDictSequential
    exploration: EGreedyModule
    loss: DTQNLoss
    eps_end: float = 0.1

    #: DTQN learns Q-values, not a state-value critic
    value_policy: TensorDictModuleBase | None = None

    def trainable_parameters(self) -> list:
        return list(self.loss.value_network_params.values(True, True))

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])

    def evaluation_policy(self) -> TensorDictModuleBase:
        self.exploration.eps.fill_(self.eps_end)
        return self.policy.eval()

    def to(self, device: torch.device | str) -> DTQNAgent:
        self.loss.to(device)
        self.policy.to(device)
        return self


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
    sequence_q = DTQNSequenceQ(net)
    loss = DTQNLoss(sequence_q, gamma=cfg.gamma, double=cfg.dtqn_double_q).to(device)
    return DTQNAgent(net=net, sequence_q=sequence_q, policy=policy, exploration=exploration, loss=loss,
                     eps_end=float(cfg.dtqn_eps_end))
