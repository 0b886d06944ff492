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
bootstrap interval over episodes (the paper's Table 2).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import pathlib
import sys

from elsllm_rl.analysis.run_evaluation import EVAL_SEED, FIGURES, evaluate_run


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=pathlib.Path)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--sample", action="store_true", help="sample actions (default: greedy)")
    parser.add_argument("--num-envs", type=int, default=8, help="envs stepped together (a divisor of --episodes)")
    parser.add_argument("--seed", type=int, default=EVAL_SEED, help="seed of the evaluation envs")
    parser.add_argument("--gif", type=pathlib.Path, default=None, help="write one episode as a GIF here")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the figures here")
    parser.add_argument("--value-error", action="store_true",
                        help="also the critic's value MSE against the discounted returns (sampled episodes)")
    parser.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    try:
        out = evaluate_run(args.run_dir, args.episodes, args.sample, args.num_envs, args.seed, args.value_error,
                           args.gif)
    except (ValueError, FileNotFoundError, ImportError) as err:
        if args.debug:
            raise
        print(f"evaluate.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(f"{out['agent']} on {out['env']} (seed {out['seed']}, {out['frames']:,} frames of training): "
          f"{out['episodes']} {out['mode']} episodes on {out['num_envs']} envs")
    for _, label in FIGURES:
        figure = out[label.replace(" ", "_")]
        print(f"  {label:>14}: {figure['mean']:.3f}  (95% CI {figure['ci95'][0]:.3f} to {figure['ci95'][1]:.3f})")
    if args.value_error:
        err = out["value_error"]
        if err is None:
            print(f"  value error: {out['agent']} has no state-value critic (DTQN learns Q-values); skipped")
        else:
            print(f"  {'value MSE':>14}: {err['mse']:.4f}  (95% CI {err['low']:.4f} to {err['high']:.4f}; "
                  f"{err['states']} states of {err['episodes']} sampled episodes)")
    if "gif" in out:
        episode = out["gif"]
        print(f"gif: {episode['path']} ({episode['length']} steps, return {episode['return']:.3f}, "
              f"success {episode['success']})")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2, default=lambda x: None if math.isnan(x) else x) + "\n")
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
