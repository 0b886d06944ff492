"""Across-task statistics: IQM, stratified bootstrap, probability of improvement."""
from __future__ import annotations

import numpy as np
import pytest

from elsllm_rl.analysis.aggregate import (
    iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)


def test_iqm_trims_a_quarter_from_each_end():
    assert iqm(np.arange(8.0)) == pytest.approx(3.5)  # mean of 2..5
    assert iqm(np.array([0.0, 0.0, 0.0, 100.0])) == 0.0  # the outlier is trimmed
    assert iqm(np.array([2.0])) == 2.0
    assert np.isnan(iqm(np.array([])))


def test_stratified_bootstrap_keeps_every_task_and_is_seeded():
    s = {"A": np.zeros(5), "B": np.ones(5)}
    value, low, high = stratified_bootstrap_ci(s, statistic=np.mean)
    # each resample holds 5 runs of A and 5 of B: the mean is always 0.5
    assert (value, low, high) == (0.5, 0.5, 0.5)
    s = {"A": np.array([0.1, 0.5, 0.9]), "B": np.array([0.2, 0.4, 0.8, 1.0])}
    assert stratified_bootstrap_ci(s, seed=3) == stratified_bootstrap_ci(s, seed=3)
    v, lo, hi = stratified_bootstrap_ci(s)
    assert lo <= v <= hi and lo < hi


def test_probability_of_improvement():
    better = {"A": np.array([0.9, 0.8, 0.95]), "B": np.array([0.7, 0.75])}
    worse = {"A": np.array([0.1, 0.2, 0.3]), "B": np.array([0.1, 0.2])}
    p, lo, hi = probability_of_improvement(better, worse)
    assert (p, lo, hi) == (1.0, 1.0, 1.0)
    assert probability_of_improvement(worse, better)[0] == 0.0
    assert probability_of_improvement(better, better)[0] == pytest.approx(0.5)  # ties count half
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(better, {"A": np.ones(2)})
