"""Statistics of episode figures: means with bootstrap confidence intervals."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["bootstrap_ci"]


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
