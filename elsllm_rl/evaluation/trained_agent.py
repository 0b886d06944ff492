"""A trained agent rebuilt from its run directory: config, env and policy with the checkpoint's weights."""
from __future__ import annotations

import pathlib
from dataclasses import dataclass
from types import SimpleNamespace

import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs import EnvBase

from elsllm_rl.agents import get_agent
from elsllm_rl.training.checkpoint import CHECKPOINT_NAME
from elsllm_rl.training.config import default_config
from elsllm_rl.training.training_env import make_training_env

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
            actor-critic operator, after the trained memory for the ablations); ``None``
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
            execution (``belief_step_kernel``, ``belief_start_cache``, ``lm_dtype``); the
            networks' shapes must not change. The agent is rebuilt on the CPU, also for a
            run trained with ``device=cuda``.

    Raises:
        FileNotFoundError: no checkpoint in ``run_dir``.
    """
    path = pathlib.Path(run_dir) / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} holds no {CHECKPOINT_NAME}: not a run directory of recipes/train.py")
    state = torch.load(path, weights_only=False, map_location="cpu")
    # keys a checkpoint predates take their train.yaml defaults, as when resuming
    cfg = {**default_config(), **state["config"], **(overrides or {})}
    cfg["device"] = "cpu"  # evaluation steps envs and the policy on the CPU, wherever the run trained
    spec = get_agent(cfg["agent"])
    env = make_training_env(cfg, num_envs, seed)
    args = SimpleNamespace(**cfg)
    if spec.loop == "dqn":
        from elsllm_rl.training.dtqn_loss import DTQNLoss

        agent = spec.build(env, args)
        # the loss holds the trained parameters, shared with the acting policy
        DTQNLoss(agent.sequence_q, gamma=cfg["gamma"], double=cfg["dtqn_double_q"]).load_state_dict(state["loss"])
        agent.exploration.eps.fill_(cfg["dtqn_eps_end"])
        policy = agent.policy
        value_policy = None
    else:
        net = spec.build(env, args)
        net.operator.load_state_dict(state["policy"])
        if net.memory is not None:
            net.memory.load_state_dict(state["memory"], strict=False)
            net.memory.refresh()
        policy = net.policy
        value_policy = net.operator if net.memory is None else TensorDictSequential(net.memory, net.operator)
        value_policy.eval()
    policy.eval()
    return TrainedAgent(config=cfg, env=env, policy=policy, frames=int(state["frames"]), value_policy=value_policy)
