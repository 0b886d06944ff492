"""Draw training curves (return, episode length, success rate vs frames) of run directories.

Runs of the same agent and env are grouped: mean over seeds with a min-max band.

    .venv/bin/python recipes/plot.py runs/elsllm_Unlock_s* runs/ppo_Unlock_s* --out docs/results/unlock.png
"""
from __future__ import annotations

import argparse
import sys

from elsllm_rl.run import plot_runs


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", help="run directories (holding metrics.csv)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--smooth", type=int, default=5, help="moving-average window in iterations")
    parser.add_argument("--title", default=None)
    parser.add_argument("--label-by", default=None, help="also group runs by this config key (e.g. collector)")
    args = parser.parse_args(argv)
    try:
        out = plot_runs(args.run_dirs, args.out, smooth=args.smooth, title=args.title, label_by=args.label_by)
    except (FileNotFoundError, ValueError) as err:
        print(f"plot.py: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
