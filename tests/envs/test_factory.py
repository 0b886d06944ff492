from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from elsllm_rl.envs import MINIGRID_TASKS, has_procgen, make_env, resolve_env_id

procgen = pytest.mark.skipif(not has_procgen(), reason="needs the procgen extra")


@pytest.mark.parametrize("num_envs", [1, 3])
@pytest.mark.parametrize(
    "env_id,options,obs_shape",
    [
        ("RandomMaze", {}, (9, 9, 3)),
        ("DoorKey-5x5", {"obs_mode": "symbolic"}, (7, 7, 3)),
        ("DoorKey-5x5", {"obs_mode": "rgb"}, (56, 56, 3)),
    ],
)
def test_check_env_specs(env_id, options, obs_shape, num_envs):
    env = make_env(env_id, num_envs=num_envs, seed=1, **options)
    check_env_specs(env, seed=1)
    td = env.rollout(10, break_when_any_done=False)
    batch = (num_envs, 10) if num_envs > 1 else (10,)
    assert td["next", "observation"].shape == (*batch, *obs_shape)
    assert td["next", "observation"].dtype == torch.uint8
    token = td["next", "token"]
    assert token.dtype == torch.float32 and token.min() >= 0 and token.max() <= 1
    for key in ("episode_return", "episode_length", "episode_success", "success"):
        assert ("next", key) in td.keys(True)


@pytest.mark.parametrize("short", sorted(MINIGRID_TASKS))
def test_every_minigrid_task_builds(short):
    env = make_env(short, num_envs=2, obs_mode="symbolic")
    check_env_specs(env)
    env_full = make_env(MINIGRID_TASKS[short])
    assert env_full.rollout(3)["next", "observation"].shape[-3:] == (56, 56, 3)


def test_symbolic_grid_is_scaled_by_true_ranges():
    env = make_env("DoorKey-5x5", obs_mode="symbolic")
    td = env.reset()
    obs = td["observation"].float().reshape(-1)
    high = torch.tensor([10.0, 5.0, 2.0]).repeat(49)
    torch.testing.assert_close(td["token"][7:], obs / high)


@procgen
@pytest.mark.procgen
@pytest.mark.parametrize("game", ["maze", "miner", "caveflyer", "dodgeball"])
def test_procgen_specs(game):
    env = make_env(f"procgen:{game}", num_envs=2)
    check_env_specs(env)
    td = env.rollout(5)
    assert td["next", "observation"].shape == (2, 5, 3, 64, 64)
    assert td["next", "token"].shape == (2, 5, 15 + 3 * 64 * 64)


@procgen
@pytest.mark.procgen
def test_procgen_partial_reset_keeps_other_envs():
    env = make_env("procgen:maze", num_envs=2, token=False)
    td = env.reset()
    td = env.rand_step(td)
    before = td["next", "observation"].clone()
    reset = env.reset(td["next"].clone().set("_reset", torch.tensor([[True], [False]])))
    torch.testing.assert_close(reset["observation"][1], before[1])


def test_resolve_names():
    assert resolve_env_id("RandomMaze").name == "elsllm/RandomMaze-v0"
    assert resolve_env_id("elsllm/RandomMaze-v0").family == "random_maze"
    assert resolve_env_id("Unlock").name == "MiniGrid-Unlock-v0"
    assert resolve_env_id("MiniGrid-Unlock-v0").short_name == "Unlock"
    assert resolve_env_id("procgen:miner").family == "procgen"
    assert resolve_env_id("procgen-dodgeball-v0").short_name == "dodgeball"
    assert resolve_env_id("caveflyer").name == "procgen:caveflyer"


def test_gymnasium_registration():
    import gymnasium as gym

    env = gym.make("elsllm/RandomMaze-v0")
    assert env.reset(seed=0)[0].shape == (9, 9, 3)


def test_unknown_env_id_is_one_clear_line():
    with pytest.raises(ValueError) as err:
        make_env("DoorKey-9x9")
    msg = str(err.value)
    assert "DoorKey-9x9" in msg and "DoorKey-5x5" in msg and "\n" not in msg


def test_bad_option_names_itself():
    with pytest.raises(ValueError, match="obs_mod"):
        make_env("DoorKey-5x5", obs_mod="rgb")
    with pytest.raises(ValueError, match="obs_mode"):
        make_env("DoorKey-5x5", obs_mode="pixels")
    with pytest.raises(ValueError, match="illegal_move"):
        make_env("RandomMaze", illegal_move="bounce")
    with pytest.raises(ValueError, match="num_envs"):
        make_env("RandomMaze", num_envs=0)


def test_procgen_without_extra_is_a_clear_error(monkeypatch):
    import elsllm_rl.envs.factory as factory

    monkeypatch.setattr(factory, "has_procgen", lambda: False)
    with pytest.raises(ImportError, match="procgen extra"):
        make_env("procgen:maze")


def test_seeding_is_reproducible():
    a = make_env("RandomMaze", num_envs=2, seed=3).rollout(20, break_when_any_done=False)
    b = make_env("RandomMaze", num_envs=2, seed=3).reset()
    torch.testing.assert_close(a["observation"][:, 0], b["observation"])


def test_episode_statistics_report_finished_episodes():
    env = make_env("RandomMaze", num_envs=4, seed=0)
    td = env.rollout(60, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1).numpy()
    rewards = td["next", "reward"].squeeze(-1).numpy()
    lengths = td["next", "episode_length"].squeeze(-1).numpy()
    returns = td["next", "episode_return"].squeeze(-1).numpy()
    assert done.any()
    # Rebuild each finished episode's return and length from the rewards.
    for env_i in range(4):
        start = 0
        for t in np.flatnonzero(done[env_i]):
            assert lengths[env_i, t] == t + 1 - start
            assert np.isclose(returns[env_i, t], rewards[env_i, start : t + 1].sum(), atol=1e-5)
            start = t + 1
