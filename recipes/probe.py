"""What the belief knows: linear probes of the true latent state from each feature set.

    .venv/bin/python recipes/probe.py --env DoorKey-6x6 --env-options "{obs_mode: symbolic}" --out DIR

Collects --envs x --steps steps with a behaviour policy (uniformly random by default, or
--policy RUN_DIR: a trained run, its actions sampled), reads the true latent variables of
every step from the simulator (elsllm_rl/probes/latents.py), computes each feature set from
the recorded tokens (the current token, frame stacks, ELSLLM's belief with the embedded
MiniLM, the same LM with random weights, HELM's belief and, unless --no-grid, every beta x
LM layer), and fits linear probes on 60% of the episodes, with the regularisation chosen on
20% and the score on the other 20%. Writes into --out: probes.csv, table.md, heatmap.png and
probe.json (docs/probes.md says what each holds).

    .venv/bin/python recipes/probe.py summary DIR [DIR ...]

prints one table over several result directories: each feature set's mean normalised score.
"""
from __future__ import annotations

import argparse
import logging
import pathlib
import shlex
import sys

import torch
import yaml

from elsllm_rl.probes.report import probe_study, summarize


def main(argv: list[str]) -> int:
    if argv and argv[0] == "summary":
        if len(argv) < 2:
            print("usage: probe.py summary RESULT_DIR [RESULT_DIR ...]", file=sys.stderr)
            return 2
        print(summarize([pathlib.Path(d) for d in argv[1:]]), end="")
        return 0
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="DoorKey-6x6")
    parser.add_argument("--env-options", default="{obs_mode: symbolic}", help='YAML, e.g. "{obs_mode: symbolic}"')
    parser.add_argument("--envs", type=int, default=64, help="envs stepped together")
    parser.add_argument("--steps", type=int, default=320, help="steps per env")
    parser.add_argument("--policy", default="random", help="random (default) or a run directory of recipes/train.py")
    parser.add_argument("--lm", default="minilm", help="the belief's LM (minilm; tiny for tests)")
    parser.add_argument("--no-grid", action="store_true", help="skip the beta x layer grid (and the heatmap)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the envs, the random policy and the splits")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="output directory")
    parser.add_argument("--debug", action="store_true", help="tracebacks instead of one-line errors")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"probe: {args.env} {args.env_options}, {args.envs} envs x {args.steps} steps, behaviour {args.policy}")

    def progress(spec, block):
        print(f"{spec.name} ({block[0]['dims']} dims, {block[0]['seconds']:.0f} s): "
              + ", ".join(f"{r['target']} {r['score']:.2f}" for r in block), flush=True)

    try:
        options = yaml.safe_load(args.env_options) or {}
        if not isinstance(options, dict):
            raise ValueError(f'--env-options must be a mapping such as "{{obs_mode: symbolic}}", got {options!r}')
        info = probe_study(args.env, args.out, options, args.envs, args.steps, args.policy, args.lm,
                           grid=not args.no_grid, seed=args.seed,
                           command="recipes/probe.py " + " ".join(shlex.quote(a) for a in argv), on_feature=progress)
    except (ValueError, FileNotFoundError, ImportError, yaml.YAMLError) as err:
        if args.debug:
            raise
        print(f"probe.py: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print("\n" + info["table"])
    print(f"wrote {args.out}/probes.csv, table.md{', heatmap.png' if info['heatmap'] else ''}, probe.json "
          f"in {info['total_seconds'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
