from __future__ import annotations

import numpy as np
import pytest

from elsllm_rl.analysis import training_seconds


def test_a_paused_iteration_counts_at_the_cap_and_ordinary_ones_in_full():
    fast_prefill = [0.2] * 10
    learning = [4.0] * 40
    m = {"time_collect": np.array([*fast_prefill, *learning, 3600.0]), "time_update": np.zeros(51)}
    assert training_seconds(m) == pytest.approx(10 * 0.2 + 40 * 4.0 + 5 * 4.0)
    assert training_seconds(m, stall_factor=1e6) == pytest.approx(2.0 + 160.0 + 3600.0)


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="stall_factor must be at least 1"):
        training_seconds({"time_update": np.ones(3)}, stall_factor=0.5)
    with pytest.raises(ValueError, match="neither time_collect nor time_update"):
        training_seconds({"frames": np.ones(3)})
    assert training_seconds({"time_update": np.array([])}) == 0.0


def test_the_cost_line_counts_runs_by_their_torch_threads():
    from collections import Counter

    from elsllm_rl.analysis.run_cost import cpu_time_line

    line = cpu_time_line("CPU time", {"ppo": 7200.0}, Counter({None: 3, 2: 1, 1: 1}))
    assert "1 run at one torch thread, 1 run at 2 torch threads, 3 runs at all of their machine's cores" in line
    assert line.endswith("ppo 2.0 h; total 2.0 CPU-hours.")
