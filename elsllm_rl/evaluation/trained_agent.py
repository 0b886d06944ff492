"""A trained agent rebuilt from its run directory: config, env and policy with the checkpoint's weights."""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from types import SimpleNamespace

from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import CHECKPOINT_NAME, RunDir, default_config
from elsllm_rl.run.config import normalise_legacy

__all__ = ["TrainedAgent", "load_trained_agent"]


@dataclass
class TrainedAgent:
    """What :func:`load_trained_agent` returns.

    Attributes:
        config: the run's configuration (from its checkpoint).
        env: the agent's env (its own transforms: the frozen belief, the LSTM primer...).
        policy: the acting policy with the trained weights; it samples its action under
            ``ExplorationType.RANDOM`` and takes the most likely one under
            ``DETERMINISTIC`` (DTQN: epsilon-greedy vs greedy).
        frames: the frames the checkpoint was trained for.
        value_policy: the policy with the critic: it acts as ``policy`` does and also
            writes the critic's ``state_value`` of the state it acts in (the whole
            actor-critic operator, after the trained belief for the ablations); ``None``
            for DTQN, which learns Q-values, not a state-value critic.
    """

    config: dict
    env: EnvBase
    policy: TensorDictModuleBase
    frames: int
    value_policy: TensorDictModuleBase | None = None


def load_trained_agent(
    run_dir: str | pathlib.Path, num_envs: int = 1, seed: int = 0, overrides: dict | None = None
) -> TrainedAgent:
    """Rebuilds the agent of ``run_dir`` from its ``checkpoint.pt`` on ``num_envs`` fresh envs.

    Args:
        run_dir: a run directory written by ``recipes/train.py``.
        num_envs: envs of the evaluation env batch.
        seed: seed of the evaluation envs (env ``i`` gets ``seed + i``).
        overrides: config keys to change before the env is built, for the belief's
            execution (``belief_start_cache``, ``lm_dtype``); the
            networks' shapes must not change. The agent is rebuilt on the CPU, also for a
            run trained with ``device=cuda``.

    Raises:
        FileNotFoundError: no checkpoint in ``run_dir``.
    """
    run = RunDir(run_dir)
    if not run.has_checkpoint():
        raise FileNotFoundError(f"{str(run_dir)!r} holds no {CHECKPOINT_NAME}: not a run directory of recipes/train.py")
    state = run.load_checkpoint()
    # keys a checkpoint predates take their train.yaml defaults, as when resuming
    cfg = {**default_config(), **normalise_legacy(state["config"]), **(overrides or {})}
    cfg["device"] = "cpu"  # evaluation steps envs and the policy on the CPU, wherever the run trained
    env = make_agent_env(cfg, num_envs, seed)
    agent = get_agent(cfg["agent"]).build(env, SimpleNamespace(**cfg))
    agent.load_state_dict(state)
    policy = agent.evaluation_policy()
    return TrainedAgent(config=cfg, env=env, policy=policy, frames=int(state["frames"]),
                        value_policy=agent.value_policy)
