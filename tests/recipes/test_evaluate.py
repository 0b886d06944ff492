"""recipes/evaluate.py: a trained run's episodes with confidence intervals, and its GIF."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest
import torch
from PIL import Image

from elsllm_rl.evaluation.rollouts import agent_view, run_episodes
from elsllm_rl.evaluation.trained_agent import load_trained_agent
from elsllm_rl.training import load_config, train

ROOT = pathlib.Path(__file__).resolve().parents[2]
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


def test_evaluate_py_prints_intervals_and_writes_the_gif_and_json(tmp_path):
    run_dir = _trained(tmp_path, "elsllm")
    gif, out = tmp_path / "episode.gif", tmp_path / "eval.json"
    res = subprocess.run(
        [sys.executable, "recipes/evaluate.py", str(run_dir), "--episodes", "4", "--gif", str(gif), "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "4 greedy episodes" in res.stdout and "95% CI" in res.stdout
    figures = json.loads(out.read_text())
    assert figures["episodes"] == 4 and len(figures["return"]["ci95"]) == 2
    with Image.open(gif) as img:
        assert img.n_frames == figures["gif"]["length"] + 1
        assert img.width > img.height  # the env and the agent's view side by side
    bad = subprocess.run([sys.executable, "recipes/evaluate.py", str(tmp_path / "nothing")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "holds no checkpoint.pt" in bad.stderr
