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


def test_the_iqm_and_the_probability_of_improvement_agree_with_rliable():
    """Numbers recorded from rliable 1.2.0 on a fixed score matrix (tests/fixtures/rliable)."""
    import json
    import pathlib

    ref = json.loads((pathlib.Path(__file__).parents[1] / "fixtures" / "rliable" / "rliable.json").read_text())

    def by_task(matrix):  # rliable's (runs, tasks) matrix as {task: runs}
        m = np.asarray(matrix)
        return {f"t{j}": m[:, j] for j in range(m.shape[1])}

    a, b, b_near = by_task(ref["a"]), by_task(ref["b"]), by_task(ref["b_near"])
    value, low, high = stratified_bootstrap_ci(a, statistic=iqm, resamples=20000)
    assert value == pytest.approx(ref["iqm_a"], abs=1e-9)
    assert (low, high) == pytest.approx(ref["iqm_a_ci"], abs=0.02)  # another bootstrap stream
    p, lo, hi = probability_of_improvement(a, b, resamples=20000)
    assert p == pytest.approx(ref["poi_a_b"], abs=1e-9) and (lo, hi) == pytest.approx(ref["poi_a_b_ci"], abs=0.02)
    # the margin: runs 0.005 apart tie, as rliable's exact ties do without the offsets
    assert probability_of_improvement(a, b_near)[0] == pytest.approx(ref["poi_a_b_near_no_margin"], abs=1e-9)
    assert probability_of_improvement(a, b_near, margin=0.01)[0] == pytest.approx(ref["poi_a_b"], abs=1e-9)
    assert probability_of_improvement(a, b_near)[0] != pytest.approx(ref["poi_a_b"], abs=1e-3)
