"""One place that chooses an agent's training loop: PPO or DTQN's Q-learning."""
from __future__ import annotations

from collections.abc import Callable

from elsllm_rl.agents import get_agent
from elsllm_rl.training.dqn_loop import train_dtqn
from elsllm_rl.training.ppo_loop import train_ppo

__all__ = ["LOOPS", "train"]

#: the training loops by the name an :class:`~elsllm_rl.agents.AgentSpec` gives in ``loop``
LOOPS: dict[str, Callable[[dict], dict]] = {"ppo": train_ppo, "dqn": train_dtqn}


def train(cfg: dict) -> dict:
    """Trains ``cfg["agent"]`` on ``cfg["env"]`` with its loop; returns the run's summary.

    Every loop writes the same run files into the run directory: ``metrics.csv`` (one row
    per iteration), ``checkpoint.pt`` (every ``checkpoint_every`` iterations and at the
    end), ``config.json``, ``summary.json`` (the final-window figures) and ``curves.png``.
    ``cfg["resume"]`` names a run directory to continue from its checkpoint.
    """
    return LOOPS[get_agent(cfg["agent"]).loop](cfg)
