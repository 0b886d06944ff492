from __future__ import annotations

import pytest

from elsllm_rl.experiments.schedule import fit_in_hours


def test_a_run_that_would_end_past_the_limit_waits_and_shorter_ones_behind_it_start():
    hours = {"a": 1.0, "long": 5.0, "b": 1.0, "c": 0.5, "d": 2.0}
    fit = fit_in_hours(list(hours), lambda run: hours[run] * 3600, 2, 2.0)
    # lanes: a [0, 1], b [0, 1]; c [1, 1.5]; long and d would end at 5 and 3: they wait, in order
    assert fit.kept == ["a", "b", "c"] and fit.left == ["long", "d"]
    assert fit.ends == [1.0, 1.0, 1.5]


def test_one_lane_keeps_the_runs_whose_running_total_fits():
    fit = fit_in_hours([0.4, 0.4, 0.4, 0.1], lambda h: h * 3600, 1, 1.0)
    assert fit.kept == [0.4, 0.4, 0.1] and fit.left == [0.4]
    assert fit.ends == pytest.approx([0.4, 0.8, 0.9])


def test_every_run_starts_when_the_limit_is_ample_and_none_when_each_is_longer():
    assert fit_in_hours(["x", "y", "z"], lambda run: 60.0, 2, 1.0).left == []
    assert fit_in_hours(["x", "y"], lambda run: 7200.0, 2, 1.0).kept == []


@pytest.mark.parametrize("hours, parallel, message", [(0, 2, "above 0 hours, got 0"), (-1, 2, "got -1"),
                                                       (1, 0, "--jobs must be at least 1, got 0")])
def test_a_limit_or_lane_count_out_of_range_is_named(hours, parallel, message):
    with pytest.raises(ValueError, match=message):
        fit_in_hours(["x"], lambda run: 1.0, parallel, hours)
