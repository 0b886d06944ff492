"""Across-task statistics of Agarwal et al. (2021, "Deep RL at the edge of the statistical
precipice"; the `rliable` library): the interquartile mean with stratified bootstrap
intervals, and the probability of improvement of one agent over another.

Scores are given per task as arrays over runs (seeds); tasks may have different numbers
of runs. A stratified bootstrap resamples the runs of each task with replacement,
separately, so that every resample keeps every task.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["iqm", "probability_of_improvement", "stratified_bootstrap_ci"]


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean: the mean of the middle 50% of the scores (25% trimmed from
    each end, as ``scipy.stats.trim_mean(x, 0.25)``).

    Examples:
        >>> iqm(np.array([0.0, 1.0, 2.0, 3.0, 100.0, 5.0, 6.0, 7.0]))
        4.0
    """
    x = np.sort(np.asarray(scores, dtype=float).ravel())
    if x.size == 0:
        return float("nan")
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def _stack_tasks(scores: Mapping[str, np.ndarray]) -> list[np.ndarray]:
    return [np.asarray(v, dtype=float).ravel() for _, v in sorted(scores.items())]


def stratified_bootstrap_ci(
    scores: Mapping[str, np.ndarray],
    statistic: Callable[[np.ndarray], float] = iqm,
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(value, low, high)`` of ``statistic`` over all tasks' runs pooled, with a
    stratified percentile-bootstrap interval (runs resampled within each task).

    Examples:
        >>> s = {"A": np.array([0.1, 0.2, 0.3]), "B": np.array([0.8, 0.9, 1.0])}
        >>> value, low, high = stratified_bootstrap_ci(s)
        >>> round(value, 2), low <= value <= high
        (0.55, True)
    """
    tasks = _stack_tasks(scores)
    rng = np.random.default_rng(seed)
    value = statistic(np.concatenate(tasks))
    rows = np.stack([np.concatenate(draw) for draw in _draws(tasks, resamples, rng)])
    samples = _iqm_rows(rows) if statistic is iqm else np.array([statistic(r) for r in rows])
    alpha = (1 - confidence) / 2
    low, high = np.quantile(samples, [alpha, 1 - alpha])
    return float(value), float(low), float(high)


def _draws(tasks: list[np.ndarray], resamples: int, rng: np.random.Generator) -> list[list[np.ndarray]]:
    """``resamples`` stratified bootstrap draws, each the runs of every task resampled with
    replacement (drawn resample by resample, task by task: one seed gives one stream)."""
    return [[t[rng.integers(0, t.size, t.size)] for t in tasks] for _ in range(resamples)]


def _iqm_rows(rows: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each row of a ``(resamples, runs)`` matrix at once."""
    x = np.sort(rows, axis=1)
    cut = int(0.25 * x.shape[1])
    return x[:, cut : x.shape[1] - cut].mean(axis=1)


def _poi(x: list[np.ndarray], y: list[np.ndarray], margin: float = 0.0) -> np.ndarray:
    """Mean over tasks of P(X > Y) + P(X ~ Y) / 2 for a run of X and a run of Y of a task,
    ``X ~ Y`` when they differ by at most ``margin`` (exactly equal at ``margin=0``). Each
    task's runs are ``(runs,)`` or, for many resamples at once, ``(resamples, runs)``."""
    per_task = []
    for a, b in zip(x, y, strict=True):
        d = a[..., :, None] - b[..., None, :]
        ties = np.abs(d) <= margin if margin > 0 else d == 0
        per_task.append(((d > 0) & ~ties).sum(axis=(-2, -1)) / (d.shape[-1] * d.shape[-2])
                        + 0.5 * ties.mean(axis=(-2, -1)))
    return np.mean(per_task, axis=0)


def probability_of_improvement(
    x: Mapping[str, np.ndarray], y: Mapping[str, np.ndarray], confidence: float = 0.95, resamples: int = 2000,
    seed: int = 0, margin: float = 0.0,
) -> tuple[float, float, float]:
    """``(P(X > Y), low, high)``: the probability that a run of agent X beats a run of
    agent Y on a task drawn uniformly (the Mann-Whitney statistic averaged over tasks;
    ties count half), with a stratified bootstrap interval over both agents' runs.
    ``margin``: runs that differ by at most this much tie (the report's practical margin: two
    runs that both solve a task a step apart are not one better than the other); ``0``:
    rliable's statistic.

    Examples:
        >>> x = {"A": np.array([1.0, 1.0]), "B": np.array([0.5, 0.5])}
        >>> y = {"A": np.array([0.0, 0.0]), "B": np.array([0.5, 0.5])}
        >>> probability_of_improvement(x, y)[0]  # always better on A, tied on B
        0.75
    """
    if sorted(x) != sorted(y):
        raise ValueError(f"both agents need the same tasks, got {sorted(x)} and {sorted(y)}")
    xs, ys = _stack_tasks(x), _stack_tasks(y)
    rng = np.random.default_rng(seed)
    value = float(_poi(xs, ys, margin))
    draws = _draws(xs + ys, resamples, rng)  # each resample draws X's tasks, then Y's
    samples = _poi([np.stack([d[j] for d in draws]) for j in range(len(xs))],
                   [np.stack([d[len(xs) + j] for d in draws]) for j in range(len(ys))], margin)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(samples, [alpha, 1 - alpha])
    return value, float(low), float(high)
