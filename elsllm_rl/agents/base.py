"""What an agent is: the one protocol both training loops and evaluation go through."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, Transform

__all__ = ["LM_KEYS", "LOOPS", "PPO_KEYS", "Agent", "PPOHooks", "TrainableAgent", "no_rules", "one_process_only"]

#: the training loops an agent can name (``elsllm_rl.training.LOOPS`` maps them to functions)
LOOPS = ("ppo", "dqn")
#: the config keys only the PPO loop reads
PPO_KEYS = frozenset({"lr", "lr_anneal", "weight_decay", "gae_lambda", "clip_eps", "ent_coef", "ent_coef_final",
                      "vf_coef", "max_grad_norm", "epochs", "minibatches", "adam_eps", "advantage_norm",
                      "gae_per_epoch", "minibatch_cut"})
#: the config keys only an agent that loads an LM reads
LM_KEYS = frozenset({"lm", "beta", "helm_beta", "window", "lm_layer", "jlp_scale", "similarity", "kebse_seed",
                     "lm_dtype", "random_lm_seed", "train_input_hidden", "belief_start_cache"})


@runtime_checkable
class TrainableAgent(Protocol):
    """What ``Agent.build`` returns, whichever loop trains it.

    Attributes:
        policy: what the collector runs (it writes ``"action"``, and for PPO its log-prob).
        value_policy: acts as ``policy`` does and also writes the critic's
            ``state_value`` (``None`` for an agent without a state-value critic, DTQN).
    """

    policy: TensorDictModuleBase
    value_policy: TensorDictModuleBase | None

    def trainable_parameters(self) -> list[torch.nn.Parameter]:
        """The parameters the optimiser updates."""

    def state_dict(self) -> dict:
        """The agent's entries of a checkpoint (top-level keys of ``checkpoint.pt``)."""

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`'s entries from a checkpoint's state."""

    def evaluation_policy(self) -> TensorDictModuleBase:
        """The acting policy in eval mode, for evaluation episodes (greedy under
        ``ExplorationType.DETERMINISTIC``)."""

    def to(self, device: torch.device | str) -> TrainableAgent:
        """Moves the trained parts to ``device``."""


class PPOHooks:
    """The learner hooks of a PPO agent whose belief is computed and trained in the policy
    (the Figure 8 ablations); this base is the agents without one, and does nothing.

    The PPO loop calls them at fixed points of an update; it knows no agent by name.
    """

    #: PPO's minibatches are whole env sequences (the belief is trained over them)
    sequence_minibatches: bool = False

    def collect_policy(self, actor: TensorDictModuleBase) -> TensorDictModuleBase:
        """What the collector runs, given the actor (default: the actor)."""
        return actor

    def value_policy(self, operator: TensorDictModuleBase) -> TensorDictModuleBase:
        """The actor-critic as evaluation runs it (default: the operator)."""
        return operator

    def before_epoch(self, data: TensorDictBase) -> None:
        """Before GAE in each epoch, on the whole ``(envs, time)`` batch."""

    def before_minibatch(self, batch: TensorDictBase, index: torch.Tensor | None) -> TensorDictBase:
        """Before the loss on one minibatch (``index``: its env rows; ``None`` for
        minibatches of single steps); returns the batch the loss reads."""
        return batch

    def after_update(self, data: TensorDictBase) -> None:
        """After the epochs of one batch."""

    def parameters(self) -> list[torch.nn.Parameter]:
        """Trainable parameters beyond the actor-critic's."""
        return []

    def state_dict(self) -> dict | None:
        """What a checkpoint keeps of them (its ``"trained_belief"`` entry)."""
        return None

    def load_state_dict(self, state: dict | None) -> None:
        """Restores :meth:`state_dict`."""

    def to(self, device: torch.device | str) -> None:
        """Moves what they hold to ``device``."""


def no_rules(cfg: dict) -> None:
    """An agent without configuration rules of its own."""


def one_process_only(name: str, why: str) -> Callable[[dict], None]:
    """The rule of an agent that trains from one process: ``num_workers=1``, ``collector=local``."""

    def check(cfg: dict) -> None:
        if cfg["num_workers"] != 1 or cfg["collector"] != "local":
            raise ValueError(f"agent={name} {why}: use num_workers=1 and collector=local")

    return check


@dataclass(frozen=True)
class Agent:
    """An agent: the env transforms it needs, the network it trains, its loop and its rules.

    Attributes:
        name: the name ``agent=`` takes.
        env_transforms: ``cfg -> list of transforms`` appended to the env.
        build: ``(env, cfg) -> TrainableAgent``.
        description: one line for listings.
        loop: the training loop (:data:`LOOPS`): ``"ppo"`` or ``"dqn"``.
        uses_lm: whether the agent loads the ``lm`` of its config.
        validate: ``cfg -> None``, raising ``ValueError`` on a configuration the agent
            cannot train with (called by :func:`elsllm_rl.run.config.validate`).
    """

    name: str
    env_transforms: Callable[[object], list[Transform]]
    build: Callable[[EnvBase, object], TrainableAgent]
    description: str
    loop: str = "ppo"
    uses_lm: bool = False
    validate: Callable[[dict], None] = field(default=no_rules)

    def __post_init__(self):
        if self.loop not in LOOPS:
            raise ValueError(f"agent {self.name!r}: loop must be one of {LOOPS}, got {self.loop!r}")

    def reads(self, key: str) -> bool:
        """Whether the agent's run depends on config ``key`` (the PPO loop's keys mean nothing
        to DTQN's, DTQN's to the PPO loop, the LM's to an agent without one): two configs that
        differ only in keys it does not read make the same run.

        Examples:
            >>> from elsllm_rl.agents import get_agent
            >>> get_agent("dtqn").reads("lr"), get_agent("dtqn").reads("rollout_len"), get_agent("ppo").reads("beta")
            (False, True, False)
        """
        if key.startswith("dtqn_"):
            return self.loop == "dqn"
        if key in PPO_KEYS:
            return self.loop == "ppo"
        if key in LM_KEYS:
            return self.uses_lm
        return True
