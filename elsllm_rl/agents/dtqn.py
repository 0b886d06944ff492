"""DTQN: a transformer over the last K observations trained from scratch with Q-learning."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.data import Categorical
from torchrl.envs import CatFrames, EnvBase, Transform
from torchrl.modules import EGreedyModule, QValueModule

from elsllm_rl.agents.actor_critic import observation_bounds
from elsllm_rl.agents.base import one_process_only
from elsllm_rl.agents.dtqn_loss import DTQNLoss
from elsllm_rl.device import resolve_device
from elsllm_rl.modules.dtqn import DTQNContextActor, DTQNetwork, DTQNSequenceQ, make_dtqn_network

__all__ = ["EPS_SCHEDULES", "DTQNAgent", "build", "env_transforms", "epsilon_at", "validate"]

#: ``geometric``: DTQN's code (kevslinger/DTQN@9f8d72b ``utils/epsilon_anneal.py``,
#: ``LinearAnneal.anneal``: ``val = max(min, val - (val - min) / duration)`` each step, set up
#: in ``run.py`` as ``LinearAnneal(1.0, 0.1, num_steps // 10)``), which is a geometric decay
#: despite its name (0.43 after ``duration`` steps); ``linear``: a straight line to the end
#: value over ``duration`` steps (TorchRL's ``EGreedyModule``; this project's runs before issue 45)
EPS_SCHEDULES = ("geometric", "linear")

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
        eps_start: epsilon before any anneal.
        eps_duration: the schedule's duration in anneals (env frames past the prefill).
        eps_schedule: one of :data:`EPS_SCHEDULES`.
    """

    net: DTQNetwork | nn.Module
    sequence_q: DTQNSequenceQ
    policy: TensorDictSequential
    exploration: EGreedyModule
    loss: DTQNLoss
    eps_end: float = 0.1
    eps_start: float = 1.0
    eps_duration: int = 1
    eps_schedule: str = "geometric"

    #: DTQN learns Q-values, not a state-value critic
    value_policy: TensorDictModuleBase | None = None

    def trainable_parameters(self) -> list:
        return list(self.loss.value_network_params.values(True, True))

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])

    def set_exploration(self, steps: int) -> float:
        """Sets the acting policy's epsilon to its schedule's value after ``steps`` anneals
        (env frames past the random prefill); returns it."""
        eps = epsilon_at(steps, self.eps_start, self.eps_end, self.eps_duration, self.eps_schedule)
        self.exploration.eps.fill_(eps)
        return eps

    def evaluation_policy(self) -> TensorDictModuleBase:
        self.exploration.eps.fill_(self.eps_end)
        return self.policy.eval()

    def to(self, device: torch.device | str) -> DTQNAgent:
        self.loss.to(device)
        self.policy.to(device)
        return self


def epsilon_at(steps: int, start: float, end: float, duration: int, schedule: str = "geometric") -> float:
    """Epsilon after ``steps`` anneals of ``schedule`` (:data:`EPS_SCHEDULES`).

    Examples:
        >>> round(epsilon_at(0, 1.0, 0.1, 1000), 3), round(epsilon_at(1000, 1.0, 0.1, 1000), 3)
        (1.0, 0.431)
        >>> epsilon_at(500, 1.0, 0.1, 1000, "linear"), epsilon_at(5000, 1.0, 0.1, 1000, "linear")
        (0.55, 0.1)
    """
    if schedule not in EPS_SCHEDULES:
        raise ValueError(f"dtqn_eps_schedule must be one of {', '.join(EPS_SCHEDULES)}, got {schedule!r}")
    duration = max(int(duration), 1)
    if schedule == "linear":
        return max(end, start - (start - end) * steps / duration)
    # the reference's loop, val -= (val - min) / duration, in closed form (duration 1 reaches min at once)
    return end + (start - end) * (1.0 - 1.0 / duration) ** steps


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
    net = make_dtqn_network(
        getattr(cfg, "dtqn_network", "reference"), shape, low, high, n_actions, context=cfg.dtqn_context,
        dim=cfg.dtqn_dim, layers=cfg.dtqn_layers, heads=cfg.dtqn_heads, obs_embed=cfg.dtqn_obs_embed,
        gating=cfg.dtqn_gating,
    ).to(device)
    # epsilon anneals over the learning frames (after the random prefill), as the reference
    # anneals over its num_steps, which follow its 50k prefill steps; the training loop sets
    # it (DTQNAgent.set_exploration) from the frames past dtqn_prefill
    learning_frames = max(cfg.total_frames - cfg.dtqn_prefill, 1)
    duration = max(1, int(cfg.dtqn_eps_fraction * learning_frames))
    # its own linear annealing (step) is not used: set_exploration sets eps from the schedule
    exploration = EGreedyModule(action_spec, eps_init=cfg.dtqn_eps_start, eps_end=cfg.dtqn_eps_end)
    policy = TensorDictSequential(
        DTQNContextActor(net),
        QValueModule(action_space="categorical"),
        exploration,
    ).to(device)
    sequence_q = DTQNSequenceQ(net)
    loss = DTQNLoss(sequence_q, gamma=cfg.gamma, double=cfg.dtqn_double_q).to(device)
    return DTQNAgent(net=net, sequence_q=sequence_q, policy=policy, exploration=exploration, loss=loss,
                     eps_end=float(cfg.dtqn_eps_end), eps_start=float(cfg.dtqn_eps_start), eps_duration=duration,
                     eps_schedule=getattr(cfg, "dtqn_eps_schedule", "geometric"))
