"""A trained run evaluated and summarised: its episodes' figures with bootstrap intervals,
its critic's value error, and a GIF of one episode (what ``recipes/evaluate.py`` prints and
Table 2 pools)."""
from __future__ import annotations

import pathlib

import torch

from elsllm_rl.analysis.statistics import bootstrap_ci, pool_value_errors
from elsllm_rl.evaluation import envs_for_episodes, load_trained_agent, record_episode, run_episodes, value_errors

__all__ = ["EVAL_SEED", "FIGURES", "evaluate_run"]

#: the seed of the evaluation envs: levels apart from every training seed's
EVAL_SEED = 1_000_000
#: (episode key, label) of the figures with an interval
FIGURES = (("episode_return", "return"), ("episode_length", "episode length"), ("episode_success", "success rate"))


def evaluate_run(run_dir: str | pathlib.Path, episodes: int = 100, sample: bool = False, num_envs: int = 8,
                 seed: int = EVAL_SEED, value_error: bool = False, gif: str | pathlib.Path | None = None) -> dict:
    """Plays ``episodes`` complete episodes of the run's trained agent on fresh envs.

    Greedy by default (``sample`` draws actions from the policy, as in training). The
    policy's random draws come from torch's generator seeded with ``seed`` (forked: the
    caller's stream is left as it was), so an evaluation repeats.

    Args:
        run_dir: a run directory with a checkpoint.
        episodes: episodes in all, shared over up to ``num_envs`` envs (a divisor of it).
        sample: sample actions instead of taking the most likely.
        num_envs: envs stepped together.
        seed: the evaluation envs' seed (env ``i`` gets ``seed + i``).
        value_error: also play ``episodes`` sampled episodes and measure the critic's MSE
            against the discounted returns (``None`` for an agent without a state-value critic).
        gif: write one more episode here as a GIF (the whole env beside what the agent sees).

    Returns:
        ``agent``, ``env``, ``seed``, ``frames``, ``episodes``, ``mode``, ``eval_seed``,
        ``num_envs``; ``return``, ``episode_length``, ``success_rate`` as ``{"mean", "ci95"}``;
        ``value_error`` (``mse``, ``low``, ``high``, ``states``, ``episodes``, ``episode_mse``,
        ``episode_length``) when asked; ``gif`` when asked.

    Raises:
        ValueError: ``episodes`` below 1. FileNotFoundError: no checkpoint in ``run_dir``.
    """
    if episodes < 1:
        raise ValueError(f"--episodes must be positive, got {episodes}")
    n = envs_for_episodes(episodes, num_envs)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        agent = load_trained_agent(run_dir, num_envs=n, seed=seed)
        cfg = agent.config
        figures = {"agent": cfg["agent"], "env": cfg["env"], "seed": cfg["seed"], "frames": agent.frames,
                   "episodes": episodes, "mode": "sampled" if sample else "greedy", "eval_seed": seed, "num_envs": n}
        played = run_episodes(agent.env, agent.policy, episodes, greedy=not sample)
        for key, label in FIGURES:
            mean, low, high = bootstrap_ci(played[key].tolist())
            figures[label.replace(" ", "_")] = {"mean": mean, "ci95": [low, high]}
        if value_error:
            figures["value_error"] = None
            if agent.value_policy is not None:
                err = value_errors(agent.env, agent.value_policy, episodes, cfg["gamma"])
                pooled = pool_value_errors([err], seed=seed)  # one run: the bootstrap over its episodes
                figures["value_error"] = {**{k: pooled[k] for k in ("mse", "low", "high", "states", "episodes")},
                                          "episode_mse": err["episode_mse"], "episode_length": err["episode_length"]}
        agent.env.close()
        if gif is not None:
            single = load_trained_agent(run_dir, num_envs=1, seed=seed + episodes)
            figures["gif"] = record_episode(single, gif, greedy=not sample)
    return figures
