"""A trained run rebuilt from its checkpoint: its episodes, its GIF, its critic's value error."""
from __future__ import annotations

import pathlib

import pytest
import torch
from PIL import Image

from elsllm_rl.evaluation.rollouts import agent_view, run_episodes
from elsllm_rl.evaluation.trained_agent import load_trained_agent
from elsllm_rl.run import load_config
from elsllm_rl.training import train

TINY = [
    "env_options={obs_mode: symbolic}", "lm=tiny", "window=16", "num_envs=2", "rollout_len=16",
    "minibatches=2", "epochs=1", "features=16", "lstm_hidden=16", "progress=false", "total_frames=64",
    "dtqn_prefill=32", "dtqn_context=4", "dtqn_layers=1", "dtqn_heads=2", "dtqn_dim=16", "dtqn_batch=2",
    "dtqn_updates_per_step=0.1", "dtqn_target_update_frames=20",
]


def _trained(tmp_path, agent: str) -> pathlib.Path:
    run_dir = tmp_path / agent
    train(load_config([f"agent={agent}", f"run_dir={run_dir}", *TINY]))
    return run_dir


@pytest.mark.parametrize("agent", ["elsllm", "lstm_ppo", "dtqn", "elsllm_train_input"])
def test_every_kind_of_agent_loads_and_plays_episodes(tmp_path, agent):
    trained = load_trained_agent(_trained(tmp_path, agent), num_envs=2, seed=5)
    out = run_episodes(trained.env, trained.policy, episodes=4, greedy=True)
    assert out["episode_return"].shape == (4,)
    assert (out["episode_length"] >= 1).all() and (out["episode_length"] <= 250).all()


def test_greedy_episodes_are_repeatable_and_the_checkpoint_weights_are_used(tmp_path):
    run_dir = _trained(tmp_path, "ppo")
    first = run_episodes(*_env_policy(run_dir), episodes=2)
    second = run_episodes(*_env_policy(run_dir), episodes=2)
    torch.testing.assert_close(first["episode_length"], second["episode_length"])
    trained = load_trained_agent(run_dir)
    state = torch.load(run_dir / "checkpoint.pt", weights_only=False)["policy"]
    loaded = dict(trained.policy.named_parameters())
    name = next(k for k in loaded if k.endswith("weight"))
    assert any(torch.equal(loaded[name], v) for v in state.values())


def _env_policy(run_dir):
    trained = load_trained_agent(run_dir, num_envs=2, seed=11)
    return trained.env, trained.policy


def test_episodes_must_divide_over_the_envs(tmp_path):
    trained = load_trained_agent(_trained(tmp_path, "ppo"), num_envs=2)
    with pytest.raises(ValueError, match="multiple of the env batch size 2"):
        run_episodes(trained.env, trained.policy, episodes=3)


def test_symbolic_view_is_drawn_as_a_picture():
    from elsllm_rl.envs import make_env

    td = make_env("DoorKey-5x5", obs_mode="symbolic", seed=0).reset()
    img = agent_view(td["observation"])
    assert img.shape == (112, 112, 3) and img.dtype.name == "uint8"


def test_evaluate_run_gives_intervals_the_value_error_the_gif_and_repeats(tmp_path):
    from elsllm_rl.analysis.run_evaluation import evaluate_run

    run_dir = _trained(tmp_path, "elsllm")
    gif = tmp_path / "episode.gif"
    figures = evaluate_run(run_dir, episodes=4, value_error=True, gif=gif)
    assert figures["episodes"] == 4 and figures["mode"] == "greedy" and len(figures["return"]["ci95"]) == 2
    err = figures["value_error"]
    assert err["episodes"] == 4 and err["low"] <= err["mse"] <= err["high"]
    with Image.open(gif) as img:
        assert img.n_frames == figures["gif"]["length"] + 1
        assert img.width > img.height  # the env and the agent's view side by side
    torch.manual_seed(123)  # the caller's stream does not change a sampled evaluation, nor is it changed
    state = torch.get_rng_state()
    sampled = evaluate_run(run_dir, episodes=4, sample=True)
    assert torch.equal(torch.get_rng_state(), state)
    assert evaluate_run(run_dir, episodes=4, sample=True) == sampled
    assert evaluate_run(_trained(tmp_path, "dtqn"), episodes=2, value_error=True)["value_error"] is None


def test_value_error_compares_the_critic_with_the_discounted_returns(tmp_path):
    from elsllm_rl.evaluation.value_error import discounted_returns, value_errors

    assert torch.allclose(discounted_returns(torch.tensor([1.0, 0.0, 2.0]), 0.5), torch.tensor([1.5, 1.0, 2.0]))
    for agent in ("elsllm", "lstm_ppo"):
        trained = load_trained_agent(_trained(tmp_path, agent), num_envs=2, seed=3)
        err = value_errors(trained.env, trained.value_policy, episodes=4, gamma=trained.config["gamma"])
        assert err["episodes"] == 4 and err["states"] == sum(err["episode_length"])
        pooled = sum(m * n for m, n in zip(err["episode_mse"], err["episode_length"], strict=True)) / err["states"]
        assert err["mse"] == pytest.approx(pooled)
    assert load_trained_agent(_trained(tmp_path, "dtqn"), num_envs=2).value_policy is None


def test_value_error_of_a_constant_critic_matches_a_hand_computed_rollout(tmp_path):
    """With V = 0.5 everywhere, the error is the mean of (0.5 - G_t)^2 over the states of
    each env's first episode, computed here from a plain rollout with the same seeds."""
    from tensordict.nn import TensorDictModule, TensorDictSequential

    from elsllm_rl.evaluation.value_error import discounted_returns, value_errors

    run_dir = _trained(tmp_path, "ppo")

    class Half(torch.nn.Module):
        def forward(self, obs):
            return torch.full((*obs.shape[:-3], 1), 0.5)

    def agent():
        trained = load_trained_agent(run_dir, num_envs=2, seed=11)
        critic = TensorDictModule(Half(), in_keys=["observation"], out_keys=["state_value"])
        return trained, TensorDictSequential(trained.policy, critic)

    trained, acts_and_values = agent()
    torch.manual_seed(0)
    err = value_errors(trained.env, acts_and_values, episodes=2, gamma=0.9)
    trained, acts_and_values = agent()
    torch.manual_seed(0)
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = trained.env.rollout(600, acts_and_values, break_when_any_done=False)
    sq, n = 0.0, 0
    for i in range(2):
        done = td["next", "done"][i, :, 0]
        end = int(done.nonzero()[0]) + 1  # each env's first episode
        g = discounted_returns(td["next", "reward"][i, :end, 0], 0.9)
        sq += float(((0.5 - g) ** 2).sum())
        n += end
    assert err["states"] == n
    assert err["mse"] == pytest.approx(sq / n)
