"""Evaluate a trained agent: N episodes with a confidence interval, and a GIF of one.

    .venv/bin/python recipes/evaluate.py RUN_DIR [--episodes 100] [--sample] [--gif episode.gif]

Loads RUN_DIR/checkpoint.pt (any agent of recipes/train.py), plays --episodes complete
episodes on fresh envs (seeds --seed, --seed+1, ...; not the training seeds), greedy by
default (--sample draws actions from the policy, as in training), and prints the mean
return, episode length and success rate, each with a 95% bootstrap confidence interval
over episodes. --gif writes one more episode as a GIF: the whole env beside what the
agent sees. --json writes the figures to a file. --value-error plays --episodes more
episodes with sampled actions and reports the mean squared error between the critic's
V(s_t) and the discounted return that followed, over every visited state, with a 95%
bootstrap interval over episodes (the seed's Table 2).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import pathlib
import sys

from elsllm_rl.evaluation.rollouts import (
    envs_for_episodes,
    record_episode,
    run_episodes,
)
from elsllm_rl.analysis.statistics import bootstrap_ci
from elsllm_rl.evaluation.trained_agent import load_trained_agent


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=pathlib.Path)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--sample", action="store_true", help="sample actions (default: greedy)")
    parser.add_argument("--num-envs", type=int, default=8, help="envs stepped together (a divisor of --episodes)")
    parser.add_argument("--seed", type=int, default=1_000_000, help="seed of the evaluation envs")
    parser.add_argument("--gif", type=pathlib.Path, default=None, help="write one episode as a GIF here")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the figures here")
    parser.add_argument("--value-error", action="store_true",
                        help="also the critic's value MSE against the discounted returns (sampled episodes)")
    parser.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be positive, got {args.episodes}")
        num_envs = envs_for_episodes(args.episodes, args.num_envs)
        agent = load_trained_agent(args.run_dir, num_envs=num_envs, seed=args.seed)
    except (ValueError, FileNotFoundError, ImportError) as err:
        if args.debug:
            raise
        print(f"evaluate.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    cfg = agent.config
    mode = "sampled" if args.sample else "greedy"
    print(f"{cfg['agent']} on {cfg['env']} (seed {cfg['seed']}, {agent.frames:,} frames of training): "
          f"{args.episodes} {mode} episodes on {num_envs} envs", flush=True)
    out = run_episodes(agent.env, agent.policy, args.episodes, greedy=not args.sample)
    figures = {"agent": cfg["agent"], "env": cfg["env"], "seed": cfg["seed"], "frames": agent.frames,
               "episodes": args.episodes, "mode": mode, "eval_seed": args.seed}
    for key, label in (("episode_return", "return"), ("episode_length", "episode length"),
                       ("episode_success", "success rate")):
        mean, low, high = bootstrap_ci(out[key].tolist())
        figures[label.replace(" ", "_")] = {"mean": mean, "ci95": [low, high]}
        print(f"  {label:>14}: {mean:.3f}  (95% CI {low:.3f} to {high:.3f})")
    if args.value_error:
        if agent.value_policy is None:
            print(f"  value error: {cfg['agent']} has no state-value critic (DTQN learns Q-values); skipped")
        else:
            from elsllm_rl.evaluation.value_error import value_errors

            err = value_errors(agent.env, agent.value_policy, args.episodes, cfg["gamma"], seed=args.seed)
            # the per-episode errors too, so several seeds' evaluations can be pooled (reproduce.py's Table 2)
            figures["value_error"] = {k: err[k] for k in ("mse", "low", "high", "states", "episodes", "episode_mse",
                                                          "episode_length")}
            print(f"  {'value MSE':>14}: {err['mse']:.4f}  (95% CI {err['low']:.4f} to {err['high']:.4f}; "
                  f"{err['states']} states of {err['episodes']} sampled episodes, gamma {cfg['gamma']})")
    agent.env.close()
    if args.gif is not None:
        single = load_trained_agent(args.run_dir, num_envs=1, seed=args.seed + args.episodes)
        episode = record_episode(single, args.gif, greedy=not args.sample)
        figures["gif"] = episode
        print(f"gif: {episode['path']} ({episode['length']} steps, return {episode['return']:.3f}, "
              f"success {episode['success']})")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2, default=lambda x: None if math.isnan(x) else x) + "\n")
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
