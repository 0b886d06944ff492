"""Train an agent with its loop: ELSLLM, PPO, LSTM-PPO, HELM, DTQN or an ablation, on any env of the paper.

Run from the repository root with the project's environment:

    .venv/bin/python recipes/train.py agent=elsllm env=DoorKey-5x5 seed=0 total_frames=200000

Every key of elsllm_rl/run/configs/train.yaml can be overridden as key=value (see
docs/training.md); resume=<run dir> continues a stopped run. --help says more.
"""
from __future__ import annotations

import sys

from elsllm_rl.training.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
