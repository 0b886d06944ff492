"""The training command line: ``key=value`` overrides in, one run trained, its result printed.

``recipes/train.py`` and ``python -m elsllm_rl.training`` (what the experiment runner
starts for each job) both run :func:`main`.
"""
from __future__ import annotations

import logging
import os
import sys

from elsllm_rl.run import load_config
from elsllm_rl.training import train

__all__ = ["USAGE", "USER_ERRORS", "main"]

#: errors that come from what the user asked for: one line, not a traceback
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, ImportError)

USAGE = """Train an agent: ELSLLM, PPO, LSTM-PPO, HELM, DTQN or an ablation, on any env of the paper.

    train.py agent=elsllm env=DoorKey-5x5 seed=0 total_frames=200000

Every key of elsllm_rl/run/configs/train.yaml can be overridden as key=value; per-task
defaults (HELM's MiniGrid settings) come from tasks.yaml, and settings=tuned adds the
tuning sweep's choice (tuned.yaml). The run directory (default runs/<agent>_<env>_s<seed>)
receives metrics.csv, checkpoint.pt, config.json, summary.json and curves.png;
resume=<run dir> continues a stopped run from its own config.json.

A bad argument (unknown key, agent or env id, a bad value, a YAML slip, a missing LM
directory, a resume that changes the run's config) ends with one line on stderr naming the
problem and exit code 2; --debug (or ELSLLM_DEBUG=1) shows the traceback instead.
"""


def main(argv: list[str], prog: str = "train.py") -> int:
    """Trains the run ``argv`` describes; returns the exit code (0, 2 on a bad argument, 130 interrupted)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    if any(a in ("-h", "--help") for a in argv):
        print(USAGE)
        return 0
    debug = "--debug" in argv or os.environ.get("ELSLLM_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    try:
        cfg = load_config(argv)
        print("config: " + " ".join(f"{k}={v}" for k, v in sorted(cfg.items())), flush=True)
        summary = train(cfg)
    except USER_ERRORS as err:
        if debug:
            raise
        message = " ".join(str(err).split())
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; resume=<run dir> continues from its last checkpoint", file=sys.stderr)
        return 130
    if summary["final_episodes"]:
        print(
            f"final ({summary['final_window']} frames window, {summary['final_episodes']} episodes): "
            f"return {summary['final_return']:.3f}, episode length {summary['final_episode_length']:.1f}, "
            f"success {summary['final_success_rate']:.2f}"
        )
    else:
        print(f"final: no episode ended in the last {summary['final_window']} frames")
    print(f"run directory: {summary['run_dir']}")
    if "curves" in summary:
        print(f"curves: {summary['curves']}")
    return 0
