from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from elsllm_rl.run import EpisodeLog, finished_episodes, plot_runs


def test_finished_episodes_and_final_window(tmp_path):
    done = torch.tensor([[False, True, False, True]]).unsqueeze(-1)
    data = TensorDict(
        {
            "next": {
                "done": done,
                "episode_return": torch.tensor([[0.0, 1.0, 0.0, -1.0]]).unsqueeze(-1),
                "episode_length": torch.tensor([[1, 2, 1, 2]]).unsqueeze(-1),
                "episode_success": done & torch.tensor([[True, True, False, False]]).unsqueeze(-1),
            }
        },
        batch_size=[1, 4],
    )
    eps = finished_episodes(data)
    assert eps["episode_return"].tolist() == [1.0, -1.0] and eps["episode_success"].tolist() == [1.0, 0.0]
    log = EpisodeLog()
    log.add(100, eps)
    log.add(30000, {k: v[:1] for k, v in eps.items()})
    final = log.final(30000, 20480)
    assert final["final_episodes"] == 1 and final["final_return"] == 1.0
    assert math.isnan(EpisodeLog().final(10, 5)["final_return"])


def test_plot_runs_draws_mean_and_spread(tmp_path):
    for seed in range(2):
        d = tmp_path / f"ppo_Unlock_s{seed}"
        d.mkdir()
        rows = ["iteration,frames,fps,episode_return,episode_length,success_rate"]
        rows += [f"{i},{i * 100},1,{0.1 * i + seed * 0.05},{50 - i},{0.1 * i}" for i in range(1, 9)]
        (d / "metrics.csv").write_text("\n".join(rows) + "\n")
    out = plot_runs(sorted(tmp_path.glob("ppo_*")), tmp_path / "curves.png")
    assert out.is_file() and out.stat().st_size > 5000


def test_curves_are_labelled_by_agent_env_and_an_optional_config_key(tmp_path):
    import json

    from elsllm_rl.run.curves import _label

    run = tmp_path / "r"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"agent": "ppo", "env": "DoorKey-5x5"}))
    (run / "config.json").write_text(json.dumps({"collector": "local"}))
    assert _label(run, "collector") == "PPO DoorKey-5x5 collector=local"
