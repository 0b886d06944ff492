"""The bootstrap, in one place: a mean's interval, a difference of means' interval, and the
value error pooled over runs (stratified by run)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["bootstrap_ci", "bootstrap_difference", "pool_value_errors"]


def bootstrap_ci(
    values: Sequence[float], confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean and its percentile-bootstrap confidence interval.

    Resamples the values with replacement ``resamples`` times (seeded: the same values
    give the same interval). One value gives a zero-width interval; none gives NaNs.

    Examples:
        >>> mean, low, high = bootstrap_ci([0.9, 0.8, 1.0, 0.95, 0.85])
        >>> round(mean, 2), low < mean < high
        (0.9, True)
    """
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return float(x.mean()), float(low), float(high)


def bootstrap_difference(
    a: Sequence[float], b: Sequence[float], confidence: float = 0.95, resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """``(mean(a) - mean(b), low, high)``: the difference of two means and its percentile
    bootstrap interval (each sample resampled with replacement on its own, seeded).

    Examples:
        >>> diff, low, high = bootstrap_difference([1.0, 1.1, 0.9], [0.0, 0.1, -0.1])
        >>> round(diff, 2), low > 0
        (1.0, True)
    """
    rng = np.random.default_rng(seed)
    xa, xb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    boots = [rng.choice(xa, len(xa)).mean() - rng.choice(xb, len(xb)).mean() for _ in range(resamples)]
    alpha = round(50 * (1 - confidence), 10)  # percent in each tail: 2.5 exactly at 95%
    low, high = np.percentile(boots, [alpha, 100 - alpha])
    return float(xa.mean() - xb.mean()), float(low), float(high)


def pool_value_errors(runs: list[dict], seed: int = 0, samples: int = 2000) -> dict:
    """One MSE over the states of several runs'
    :func:`~elsllm_rl.evaluation.value_error.value_errors` (seeds of one agent),
    with a 95% bootstrap interval stratified by run: each resample draws every run's
    episodes from that run's own, so each seed keeps its weight.

    Args:
        runs: :func:`~elsllm_rl.evaluation.value_error.value_errors` results, each with
            ``episode_mse`` and ``episode_length``.
        seed: the bootstrap's seed.
        samples: bootstrap resamples.

    Returns:
        ``mse`` (over every state of every run), ``low``/``high``, ``states``, ``episodes``
        and ``runs``.

    Examples:
        >>> a = {"episode_mse": [0.0, 0.0], "episode_length": [10, 10]}
        >>> b = {"episode_mse": [1.0, 1.0], "episode_length": [5, 5]}
        >>> round(pool_value_errors([a, b])["mse"], 4)
        0.3333
    """
    if not runs:
        raise ValueError("pool_value_errors needs at least one run's value errors")
    for i, run in enumerate(runs):
        if len(run.get("episode_mse", [])) != len(run.get("episode_length", [])) or not run.get("episode_mse"):
            raise ValueError(f"run {i} has no per-episode value errors (episode_mse and episode_length of one length)")
    rng = np.random.default_rng(seed)
    sq_total = np.zeros(samples)
    len_total = np.zeros(samples)
    sq_all = len_all = 0.0
    for run in runs:
        ln = np.asarray(run["episode_length"], dtype=float)
        sq = np.asarray(run["episode_mse"], dtype=float) * ln
        idx = rng.integers(0, len(sq), size=(samples, len(sq)))
        sq_total += sq[idx].sum(1)
        len_total += ln[idx].sum(1)
        sq_all += float(sq.sum())
        len_all += float(ln.sum())
    low, high = np.quantile(sq_total / len_total, [0.025, 0.975])
    return {
        "mse": sq_all / len_all,
        "low": float(low),
        "high": float(high),
        "states": int(len_all),
        "episodes": sum(len(r["episode_mse"]) for r in runs),
        "runs": len(runs),
    }
