"""How well a critic knows the value of the states its policy visits (the paper's Table 2)."""
from __future__ import annotations

import numpy as np
import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["discounted_returns", "value_errors"]


def discounted_returns(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    """``G_t = r_t + gamma r_{t+1} + ...`` to the end of one episode's ``(T,)`` rewards.

    Examples:
        >>> discounted_returns(torch.tensor([0.0, 0.0, 1.0]), 0.5)
        tensor([0.2500, 0.5000, 1.0000])
    """
    out = torch.empty_like(rewards)
    running = 0.0
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = float(rewards[t]) + gamma * running
        out[t] = running
    return out


def value_errors(env: EnvBase, value_policy, episodes: int, gamma: float, greedy: bool = False) -> dict:
    """The squared error between the critic's ``V(s_t)`` and the discounted return that
    followed, over every state of ``episodes`` complete episodes.

    The policy acts (sampled by default: the critic estimates the value of the stochastic
    policy), the critic's value of each state it acts in is recorded, and each episode's
    true discounted returns are computed from its rewards. An episode cut by the time
    limit counts the rewards it got (MiniGrid's time-outs end the episode for good).

    Args:
        env: the agent's env (``TrainedAgent.env``), a batch of envs.
        value_policy: ``TrainedAgent.value_policy``: acts and writes ``state_value``.
        episodes: complete episodes in all (a multiple of the batch size).
        gamma: the discount (the run's ``gamma``).
        greedy: take the most likely action instead of sampling.

    Returns:
        ``mse`` (over all states), ``states``, ``episodes`` and the per-episode
        ``episode_mse`` and ``episode_length`` lists (the interval over episodes is
        :func:`~elsllm_rl.analysis.statistics.pool_value_errors`').
    """
    n = max(1, env.batch_size.numel())
    if episodes < 1 or episodes % n:
        raise ValueError(f"episodes={episodes} must be a positive multiple of the env batch size {n}")
    quota = episodes // n
    counts = [0] * n
    values: list[list[float]] = [[] for _ in range(n)]
    rewards: list[list[float]] = [[] for _ in range(n)]
    sq_sums, lengths = [], []
    mode = ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM
    with torch.no_grad(), set_exploration_type(mode):
        td = env.reset()
        while min(counts) < quota:
            td = value_policy(td)
            v = td.get("state_value").reshape(n).tolist()
            td, td_root = env.step_and_maybe_reset(td)
            r = td.get(("next", "reward")).reshape(n).tolist()
            done = td.get(("next", "done")).reshape(n).tolist()
            for i in range(n):
                values[i].append(v[i])
                rewards[i].append(r[i])
                if done[i]:
                    if counts[i] < quota:
                        g = discounted_returns(torch.tensor(rewards[i]), gamma)
                        err = (torch.tensor(values[i]) - g) ** 2
                        sq_sums.append(float(err.sum()))
                        lengths.append(len(rewards[i]))
                        counts[i] += 1
                    values[i], rewards[i] = [], []
            td = td_root
    sq, ln = np.array(sq_sums), np.array(lengths, dtype=float)
    return {"mse": float(sq.sum() / ln.sum()), "states": int(ln.sum()), "episodes": len(lengths),
            "episode_mse": (sq / ln).tolist(), "episode_length": [int(x) for x in ln]}
