from __future__ import annotations

import pytest
import torch

from elsllm_rl.run import load_config
from elsllm_rl.training import train
from elsllm_rl.training.threads import available_cores, default_threads


def test_omp_num_threads_wins_over_the_cores_and_a_bad_value_is_ignored(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert default_threads(workers=2) == 3
    for bad in ("0", "-2", "two", ""):
        monkeypatch.setenv("OMP_NUM_THREADS", bad)
        assert default_threads(workers=1) == available_cores()
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert default_threads(workers=available_cores() + 1) == 1
    with pytest.raises(ValueError, match="workers must be positive"):
        default_threads(workers=0)


@pytest.mark.parametrize("agent", ["ppo", "dtqn"])
def test_a_run_with_threads_null_takes_omp_num_threads(tmp_path, monkeypatch, agent):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")  # not more than the 2 cores: oversubscribed, tiny ops crawl
    torch.set_num_threads(1)
    extra = ["num_envs=2", "rollout_len=8"] + (
        ["dtqn_prefill=8", "dtqn_context=6", "dtqn_dim=16", "dtqn_heads=2", "dtqn_batch=4"] if agent == "dtqn" else [])
    train(load_config([f"agent={agent}", "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "features=16",
                       "progress=false", "total_frames=16", f"run_dir={tmp_path / 'run'}", *extra]))
    assert torch.get_num_threads() == 2
    torch.set_num_threads(1)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    train(load_config([f"agent={agent}", "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "features=16",
                       "progress=false", "total_frames=16", "threads=2", f"run_dir={tmp_path / 'run2'}", *extra]))
    assert torch.get_num_threads() == 2
