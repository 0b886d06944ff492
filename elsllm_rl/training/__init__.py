"""Training: the PPO and DTQN loops (they know no agent by name), the collectors, and
:func:`train`, which gives a run's config to its agent's loop."""
from __future__ import annotations

from collections.abc import Callable

from elsllm_rl.agents import get_agent
from elsllm_rl.training.dtqn import train_dtqn
from elsllm_rl.training.ppo import train_ppo

__all__ = ["LOOPS", "train"]

#: the training loops by the name an :class:`~elsllm_rl.agents.Agent` gives in ``loop``
LOOPS: dict[str, Callable[[dict], dict]] = {"ppo": train_ppo, "dqn": train_dtqn}


def train(cfg: dict) -> dict:
    """Trains ``cfg["agent"]`` on ``cfg["env"]`` with its loop; returns the run's summary.

    ``cfg`` is a resolved configuration (:func:`elsllm_rl.run.load_config`). Every loop
    writes the same run files (:class:`~elsllm_rl.run.RunDir`): ``metrics.csv``,
    ``checkpoint.pt``, ``config.json``, ``summary.json`` and ``curves.png``.
    ``cfg["resume"]`` names a run directory to continue from its checkpoint.
    """
    return LOOPS[get_agent(cfg["agent"]).loop](cfg)
