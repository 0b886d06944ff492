"""A run's ``metrics.csv``: one row per iteration, written as it trains, read back as columns."""
from __future__ import annotations

import csv
import pathlib

import numpy as np
import torch

__all__ = ["METRIC_COLUMNS", "MetricsWriter", "mean_or_nan", "read_metrics"]

#: the columns of metrics.csv, in order
METRIC_COLUMNS = (
    "iteration", "frames", "fps", "episode_return", "episode_length", "success_rate", "episodes",
    "loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx", "clip_fraction",
    "lr", "ent_coef", "epsilon", "q_mean", "time_collect", "time_update",
    "eval_return", "eval_episode_length", "eval_success_rate",  # greedy evaluation episodes (DTQN's protocol)
)


def mean_or_nan(x: torch.Tensor) -> float:
    """The mean of ``x``, NaN when it is empty (an iteration in which no episode ended)."""
    return float(x.mean()) if x.numel() else float("nan")


class MetricsWriter:
    """Writes ``metrics.csv`` row by row (flushed after each).

    Args:
        path: the CSV file.
        keep_until_iteration: resuming, keep the rows up to this iteration (the ones the
            checkpoint covers) and drop those after it; ``None``: start a new file.
    """

    def __init__(self, path: pathlib.Path, keep_until_iteration: int | None):
        self.path = path
        rows = []
        if keep_until_iteration is not None and path.is_file():
            with path.open() as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= keep_until_iteration]
        self.file = path.open("w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=METRIC_COLUMNS)
        self.writer.writeheader()
        for r in rows:
            self.writer.writerow(r)
        self.file.flush()

    def write(self, row: dict) -> None:
        self.writer.writerow({k: row.get(k, "") for k in METRIC_COLUMNS})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def read_metrics(run_dir: str | pathlib.Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``metrics.csv`` as float arrays (empty cells are NaN).

    Raises:
        FileNotFoundError: no ``metrics.csv`` in ``run_dir``.
        ValueError: it has no rows yet.
    """
    path = pathlib.Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: not a run directory")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no rows yet")
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}
