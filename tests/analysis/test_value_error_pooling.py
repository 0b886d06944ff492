from __future__ import annotations

import pytest

from elsllm_rl.analysis.statistics import pool_value_errors


def test_pooling_weighs_every_state_once_and_keeps_each_seed_in_every_resample():
    a = {"episode_mse": [0.0, 0.0, 0.0], "episode_length": [10, 10, 10]}
    b = {"episode_mse": [1.0, 1.0], "episode_length": [5, 25]}
    pooled = pool_value_errors([a, b])
    assert pooled["mse"] == pytest.approx(30 / 60)
    assert (pooled["states"], pooled["episodes"], pooled["runs"]) == (60, 5, 2)
    # each resample keeps 3 of a's episodes and 2 of b's: never all of one seed, so never below 10/40
    assert 10 / 40 <= pooled["low"] <= pooled["mse"] <= pooled["high"] <= 50 / 80
    assert pool_value_errors([a, b]) == pooled  # seeded


def test_pooling_names_a_run_without_per_episode_errors():
    with pytest.raises(ValueError, match="run 1 has no per-episode value errors"):
        pool_value_errors([{"episode_mse": [0.1], "episode_length": [3]}, {"mse": 0.1}])
    with pytest.raises(ValueError, match="at least one run"):
        pool_value_errors([])
