from __future__ import annotations

import functools

import pytest
import torch
import torch.nn.functional as F
from torchrl.collectors import MultiSyncCollector
from torchrl.envs.utils import check_env_specs

from elsllm_rl.envs import make_env

D_A = 4  # RandomMaze actions


def _act(env, td, actions):
    td = td.clone()
    td["action"] = torch.as_tensor(actions)
    return env.step(td)


def test_exact_values_after_known_actions():
    env = make_env("RandomMaze", seed=0)
    td = env.reset()
    obs = td["observation"].float().reshape(-1) / 255
    torch.testing.assert_close(td["token"], torch.cat([torch.zeros(D_A), obs]))
    for action in (2, 0, 3):
        td = _act(env, td, action)
        nxt = td["next"]
        if nxt["done"].item():
            break
        expected = torch.cat(
            [F.one_hot(torch.tensor(action), D_A).float(), nxt["observation"].float().reshape(-1) / 255]
        )
        torch.testing.assert_close(nxt["token"], expected)
        td = nxt


def _step_all(env, td, actions):
    td = td.clone()
    td["action"] = torch.as_tensor(actions)
    out = env.step(td)
    return out["next"]


@pytest.mark.parametrize("parallel", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_partial_reset_touches_only_reset_envs(parallel):
    # MiniGrid: turning left/right (0/1) never ends an episode, so the state is known.
    env = make_env("DoorKey-5x5", num_envs=3, seed=0, obs_mode="symbolic", parallel=parallel)
    try:
        check_env_specs(env)
        td = env.reset()
        td = _step_all(env, td, [0, 1, 0])
        assert td["token"][:, :7].argmax(-1).tolist() == [0, 1, 0]
        before = td["token"].clone()
        td["_reset"] = torch.tensor([[False], [True], [False]])
        out = env.reset(td)
        torch.testing.assert_close(out["token"][0], before[0])
        torch.testing.assert_close(out["token"][2], before[2])
        assert out["token"][1, :7].eq(0).all()
        assert out["episode_length"][:, 0].tolist() == [1, 0, 1]
        nxt = _step_all(env, out, [1, 1, 1])
        assert nxt["token"][:, :7].argmax(-1).tolist() == [1, 1, 1]
    finally:
        env.close()


def _check_tokens_follow_actions(data, d_a):
    """In every trajectory, the token's action part is a_{t-1}, or zeros after a reset."""
    action = data["action"]
    token = data["token"][..., :d_a]
    next_token = data["next", "token"][..., :d_a]
    torch.testing.assert_close(next_token, F.one_hot(action, d_a).float())
    done = data["next", "done"].squeeze(-1)
    same_traj = data["collector", "traj_ids"][..., 1:] == data["collector", "traj_ids"][..., :-1]
    prev_action = F.one_hot(action[..., :-1], d_a).float()
    cont = same_traj & ~done[..., :-1]
    torch.testing.assert_close(token[..., 1:, :][cont], prev_action[cont])
    starts = ~same_traj
    assert starts.any(), "the test needs some episode starts"
    assert token[..., 1:, :][starts].eq(0).all()


@pytest.mark.slow
def test_partial_resets_inside_multisync_collector():
    make = functools.partial(make_env, "RandomMaze", num_envs=2, seed=0)
    collector = MultiSyncCollector([make, make], None, frames_per_batch=80, total_frames=160, cat_results="stack")
    try:
        for data in collector:
            data = data.reshape(-1, data.shape[-1])
            _check_tokens_follow_actions(data, D_A)
    finally:
        collector.shutdown()


def test_token_spec_and_dims():
    env = make_env("Unlock")
    assert env.observation_spec["token"].shape == (7 + 56 * 56 * 3,)
    env = make_env("RandomMaze", num_envs=2)
    assert env.observation_spec["token"].shape == (2, D_A + 243)
