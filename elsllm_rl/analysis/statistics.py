"""The bootstrap, in one place: a mean's interval, a difference of means' interval, and the
value error pooled over runs (stratified by run)."""
from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

__all__ = ["bootstrap_ci", "bootstrap_difference", "detectable_difference", "holm", "permutation_test",
           "pool_value_errors"]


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


@functools.lru_cache(maxsize=32)
def _every_split(n_a: int, n_b: int) -> np.ndarray:
    """Every boolean assignment of ``n_a`` of ``n_a + n_b`` values to the first group (read-only)."""
    import itertools
    import math

    n = n_a + n_b
    masks = np.zeros((math.comb(n, n_a), n), dtype=bool)
    for i, idx in enumerate(itertools.combinations(range(n), n_a)):
        masks[i, list(idx)] = True
    masks.flags.writeable = False
    return masks


def _splits(n_a: int, n_b: int, resamples: int, rng: np.random.Generator) -> np.ndarray:
    """Boolean ``(S, n_a + n_b)`` assignments to the first group: every split when there are
    at most ``resamples`` of them, else ``resamples`` random ones (the observed one first)."""
    import math

    n = n_a + n_b
    if math.comb(n, n_a) <= resamples:
        return _every_split(n_a, n_b)
    masks = np.zeros((resamples, n), dtype=bool)
    masks[0, :n_a] = True
    # one shuffle a row: the same draws as ``rng.permutation(n)`` row after row, 18x faster
    picks = rng.permuted(np.tile(np.arange(n), (resamples - 1, 1)), axis=1)[:, :n_a]
    masks[np.arange(1, resamples)[:, None], picks] = True
    return masks


def permutation_test(a: Sequence[float], b: Sequence[float], resamples: int = 20000, seed: int = 0) -> float:
    """The two-sided p-value of ``mean(a) - mean(b)`` by a permutation test: the share of the
    ways of splitting the pooled values into groups of those sizes whose difference of means
    is at least as large in magnitude as the observed one (every split when there are at
    most ``resamples``, else a seeded random ``resamples`` of them, the observed one among
    them). Exact under exchangeability: two agents that learn alike are called apart at most
    at the level asked, whatever the shape of their returns (seeds that split between solving
    and failing included).

    Examples:
        >>> round(permutation_test([1.0, 1.1, 0.9, 1.2, 1.05], [0.0, 0.1, -0.1, 0.2, 0.05]), 4)  # 2 of 252 splits
        0.0079
        >>> permutation_test([0.5, 0.5], [0.5, 0.5])
        1.0
    """
    x = np.concatenate([np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)])
    n_a = len(a)
    masks = _splits(n_a, len(b), resamples, np.random.default_rng(seed))
    sums = masks.astype(np.float64) @ x
    diffs = sums / n_a - (x.sum() - sums) / len(b)
    observed = np.mean(a) - np.mean(b)
    return float(np.mean(np.abs(diffs) >= abs(observed) - 1e-12))


def holm(pvalues: dict) -> dict:
    """Holm's step-down adjustment of a family of p-values (``{key: p}`` -> ``{key: adjusted p}``):
    calling the keys whose adjusted p is below ``alpha`` holds the chance of any false call in
    the family at ``alpha``, whatever the dependence between the tests.

    Examples:
        >>> holm({"a": 0.01, "b": 0.04, "c": 0.03})
        {'a': 0.03, 'b': 0.06, 'c': 0.06}
    """
    order = sorted(pvalues, key=pvalues.get)
    m, running, out = len(order), 0.0, {}
    for i, key in enumerate(order):
        running = max(running, min(1.0, (m - i) * pvalues[key]))
        out[key] = round(running, 12)
    return {key: out[key] for key in pvalues}


def detectable_difference(sd: float, n_a: int, n_b: int, alpha: float = 0.05, power: float = 0.8) -> float:
    """The difference of means that :func:`permutation_test` finds at level ``alpha`` in
    ``power`` of trials, for two groups of ``n_a`` and ``n_b`` values with spread ``sd``
    (normal noise; it scales with ``sd``: :func:`_unit_detectable` is simulated once per group
    sizes). ``inf`` when the group sizes can never reach ``alpha`` (the smallest p of an
    exact test is 2 over the number of splits).

    Examples:
        >>> round(detectable_difference(0.1, 5, 5), 2) > 0.1
        True
        >>> detectable_difference(0.1, 3, 3)  # 3 against 3: p is never below 0.1
        inf
    """
    import math

    if 2 / math.comb(n_a + n_b, n_a) > alpha:
        return math.inf
    return max(sd, 0.0) * _unit_detectable(n_a, n_b, alpha, power)


@functools.lru_cache(maxsize=256)
def _unit_detectable(n_a: int, n_b: int, alpha: float, power: float, trials: int = 400, seed: int = 0) -> float:
    """:func:`detectable_difference` at ``sd = 1``: bisection over ``trials`` simulated pairs
    of groups (seeded)."""
    rng = np.random.default_rng(seed)
    masks = _splits(n_a, n_b, 2000, rng).astype(np.float64)
    noise = rng.standard_normal((trials, n_a + n_b))

    def found(delta: float) -> float:
        x = noise.copy()
        x[:, :n_a] += delta
        sums = x @ masks.T  # (trials, splits)
        diffs = sums / n_a - (x.sum(1, keepdims=True) - sums) / n_b
        observed = x[:, :n_a].mean(1) - x[:, n_a:].mean(1)
        p = np.mean(np.abs(diffs) >= np.abs(observed)[:, None] - 1e-12, axis=1)
        return float(np.mean(p < alpha))

    low, high = 0.0, 8.0
    for _ in range(20):
        mid = (low + high) / 2
        low, high = (mid, high) if found(mid) < power else (low, mid)
    return high
