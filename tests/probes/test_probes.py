"""Belief probes: latent targets, feature sets, linear probes on held-out episodes, the recipe."""
from __future__ import annotations

import pathlib

import pytest
import torch

from elsllm_rl import BeliefTransform, make_env
from elsllm_rl.probes.data import ProbeData, collect_probe_data
from elsllm_rl.probes.features import (
    FeatureSpec,
    belief_features,
    compute_features,
)
from elsllm_rl.probes.latents import SINCE_CAP, Target
from elsllm_rl.probes.linear import episode_split
from elsllm_rl.probes.scores import run_probes
from elsllm_rl.run import load_config
from elsllm_rl.training import train
from tests.scripts import run_script

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _history_data(n_envs=16, steps=240, episode_len=24, classes=6, seed=0) -> ProbeData:
    """A toy world whose latent state is a deterministic function of past tokens.

    Each token is the one-hot of a random class ``c_t``; ``sum3`` is ``c_{t-1} + c_{t-2} +
    c_{t-3}`` (steps before the episode count 0) and ``lag2`` the class two steps back (0
    before the episode). A 4-token frame stack holds both; the current token neither.
    """
    g = torch.Generator().manual_seed(seed)
    c = torch.randint(1, classes, (n_envs, steps), generator=g)
    tokens = torch.nn.functional.one_hot(c, classes).float()
    pos = torch.arange(steps) % episode_len
    is_init = (pos == 0).expand(n_envs, steps).clone()
    episode = (torch.cumsum(is_init.reshape(-1).long(), 0) - 1).reshape(n_envs, steps)

    def lag(k):
        out = torch.zeros_like(c)
        out[:, k:] = c[:, :-k]
        return torch.where(pos[None, :] >= k, out, 0)

    # two continuous targets of different means: each probe needs its own intercept
    latents = {"sum3": (lag(1) + lag(2) + lag(3)).float(), "lag1_plus_100": lag(1).float() + 100.0,
               "lag2": lag(2).float()}
    targets = (Target("sum3", "continuous"), Target("lag1_plus_100", "continuous"), Target("lag2", "discrete", classes))
    return ProbeData(tokens, is_init, episode, latents, targets, num_actions=0)


def _scores(rows):
    return {(r["feature"], r["target"]): r for r in rows}


def test_frame_stack_recovers_a_history_latent_and_the_current_token_does_not():
    data = _history_data()
    specs = [FeatureSpec("token", "token"), FeatureSpec("stack4", "stack", {"k": 4})]
    s = _scores(run_probes(data, specs))
    assert s[("stack4", "sum3")]["score"] > 0.99
    assert s[("stack4", "lag1_plus_100")]["score"] > 0.99
    assert abs(s[("token", "lag1_plus_100")]["score"]) < 0.05
    assert s[("stack4", "lag2")]["score"] > 0.99
    assert s[("token", "sum3")]["score"] < 0.05
    assert s[("token", "lag2")]["score"] < 0.4  # about chance (the majority class)
    assert s[("token", "lag2")]["chance"] < 0.4
    for row in s.values():
        assert row["low"] <= row["score"] <= row["high"]
        assert row["test_episodes"] > 20


class _HistoryEnv:
    """A toy gymnasium env whose latent state is a function of past observations: each step
    shows a random symbol (one-hot, 1x1xK) and the latent ``lag2`` is the symbol shown two
    steps before (0 before that), ``sum3`` the sum of the last three shown before now."""

    def __new__(cls):
        import gymnasium as gym
        import numpy as np

        from elsllm_rl.probes.latents import Target

        class HistoryEnv(gym.Env):
            latent_targets = (Target("sum3", "continuous"), Target("lag2", "discrete", 5))
            observation_space = gym.spaces.Box(0, 1, (1, 1, 5), dtype=np.uint8)
            action_space = gym.spaces.Discrete(2)

            def _obs(self):
                self.shown.append(int(self.np_random.integers(1, 5)))
                return np.eye(5, dtype=np.uint8)[self.shown[-1]].reshape(1, 1, 5)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                self.shown, self.t = [], 0
                return self._obs(), {}

            def step(self, action):
                self.t += 1
                return self._obs(), 0.0, False, self.t >= 20, {}

            def latents(self):
                past = self.shown[:-1]
                return {"sum3": sum(past[-3:]), "lag2": self.shown[-3] if len(self.shown) >= 3 else 0}

        return HistoryEnv()


def test_a_toy_env_that_states_its_latents_is_probed_end_to_end():
    """Through collect_probe_data and run_probes: a frame stack that covers the history
    recovers the latents, the current token does not."""
    from torchrl.envs import TransformedEnv

    from elsllm_rl.envs.gymnasium_batch import GymnasiumBatchEnv
    from elsllm_rl.transforms import ActionObservationToken

    env = TransformedEnv(GymnasiumBatchEnv([_HistoryEnv] * 8), ActionObservationToken())
    data = collect_probe_data(env, num_envs=8, steps=400, seed=0)
    assert [t.name for t in data.targets] == ["sum3", "lag2"]
    assert data.num_episodes >= 8 * 400 // 21
    s = _scores(run_probes(data, [FeatureSpec("token", "token"), FeatureSpec("stack4", "stack", {"k": 4})]))
    assert s[("stack4", "sum3")]["score"] > 0.99 and s[("stack4", "lag2")]["score"] > 0.99
    # the token knows only that an episode starts (no previous action): far below the stack
    assert s[("token", "sum3")]["score"] < 0.5 and s[("token", "lag2")]["score"] < 0.45


def test_probe_fitting_is_deterministic_for_a_seed():
    data = _history_data(n_envs=8, steps=120)
    specs = [FeatureSpec("stack2", "stack", {"k": 2})]
    a = [{k: v for k, v in r.items() if k != "seconds"} for r in run_probes(data, specs, seed=3)]
    b = [{k: v for k, v in r.items() if k != "seconds"} for r in run_probes(data, specs, seed=3)]
    assert a == b


def test_episode_split_never_puts_an_episode_on_two_sides():
    episode = torch.arange(50).repeat_interleave(7)
    part = episode_split(episode, seed=1)
    for e in range(50):
        assert len(set(part[episode == e].tolist())) == 1
    counts = torch.bincount(torch.stack([part[episode == e][0] for e in range(50)]), minlength=3)
    assert counts.tolist() == [30, 10, 10]
    assert not torch.equal(part, episode_split(episode, seed=2))


def test_frame_stack_is_zero_before_the_episode():
    data = _history_data(n_envs=1, steps=10, episode_len=5)
    stack = compute_features(data, FeatureSpec("s", "stack", {"k": 3}))
    d = data.tokens.shape[-1]
    assert torch.equal(stack[0, 5, : 2 * d], torch.zeros(2 * d))  # episode start: only the current token
    assert torch.equal(stack[0, 5, 2 * d :], data.tokens[0, 5])
    assert torch.equal(stack[0, 7, :d], data.tokens[0, 5])


def test_minigrid_latents_follow_the_episode():
    data = collect_probe_data("DoorKey-5x5", num_envs=3, steps=80, seed=0, env_options={"obs_mode": "symbolic"})
    names = [t.name for t in data.targets]
    assert names[:3] == ["pos_x", "pos_y", "direction"]
    assert {"carrying_key", "key_seen", "key_since_seen", "door_open", "door_locked", "door_seen"} <= set(names)
    assert data.tokens.shape == (3, 80, 7 + 7 * 7 * 3)
    assert torch.equal(data.is_init[:, 0], torch.ones(3, dtype=torch.bool))
    assert (data.tokens[data.is_init][:, :7] == 0).all()  # no previous action at an episode start
    assert data.latents["direction"].min() >= 0 and data.latents["direction"].max() <= 3
    seen, since = data.latents["door_seen"], data.latents["door_since_seen"]
    assert ((since < SINCE_CAP) <= (seen == 1)).all()  # seen within the cap -> seen
    for i in range(3):
        for t in range(1, 80):
            if not data.is_init[i, t]:
                assert seen[i, t] >= seen[i, t - 1]  # "seen this episode" never goes back
                assert data.episode[i, t] == data.episode[i, t - 1]
            else:
                assert data.episode[i, t] == data.episode[i, t - 1] + 1 or i > 0


def test_door_names_follow_the_task():
    """Unlock draws its door's colour per episode (one name for it); RedBlueDoors names two."""
    unlock = collect_probe_data("Unlock", num_envs=4, steps=5, env_options={"obs_mode": "symbolic"})
    assert "door_open" in unlock.latents and "door_locked" in unlock.latents
    doors = collect_probe_data("RedBlueDoors-6x6", num_envs=2, steps=5, env_options={"obs_mode": "symbolic"})
    assert {"door_red_open", "door_blue_open", "door_red_seen"} <= set(doors.latents)
    assert "carrying_key" not in doors.latents


def test_random_maze_latents():
    data = collect_probe_data("RandomMaze", num_envs=2, steps=30, env_options={"illegal_move": "stay"})
    assert [t.name for t in data.targets] == ["pos_row", "pos_col", "goal_dx", "goal_dy", "goal_direction"]
    assert data.latents["goal_direction"].max() <= 7
    # the goal sits at the bottom-right interior cell, so it is never up-left of the agent
    assert (data.latents["goal_dx"] >= 0).all() and (data.latents["goal_dy"] >= 0).all()


def test_replayed_beliefs_equal_the_belief_transforms():
    env = make_env("DoorKey-5x5", num_envs=3, seed=0, obs_mode="symbolic")
    env.append_transform(BeliefTransform(lm="tiny", beta=2.0, window=8))
    torch.manual_seed(0)
    td = env.rollout(30, break_when_any_done=False)
    done = td["next", "done"][..., 0]
    is_init = torch.zeros_like(done)
    is_init[:, 0] = True
    is_init[:, 1:] = done[:, :-1]
    episode = (torch.cumsum(is_init.reshape(-1).long(), 0) - 1).reshape(is_init.shape)
    data = ProbeData(td["token"], is_init, episode, {}, (), num_actions=7)
    replay = belief_features(data, {"lm": "tiny", "beta": 2.0, "window": 8, "jlp_scale": "paper", "similarity": "dot"})
    torch.testing.assert_close(replay, td["belief"], atol=1e-5, rtol=1e-5)


@pytest.mark.long
def test_a_probe_study_writes_its_files_and_the_summary_reads_them(tmp_path):
    from elsllm_rl.probes.report import probe_study, summarize

    run_dir = tmp_path / "ppo"
    train(load_config(["agent=ppo", f"run_dir={run_dir}", "env_options={obs_mode: symbolic}", "num_envs=2",
                       "rollout_len=16", "minibatches=2", "epochs=1", "features=16", "progress=false",
                       "total_frames=64"]))
    out = tmp_path / "probe"
    info = probe_study("DoorKey-5x5", out, {"obs_mode": "symbolic"}, envs=4, steps=40, policy=str(run_dir),
                       lm="tiny", grid=False, command="recipes/probe.py ...")
    for name in ("probes.csv", "table.md", "probe.json"):
        assert (out / name).is_file(), name
    assert not info["heatmap"] and info["policy"] == str(run_dir) and info["frames"] == 160
    table = (out / "table.md").read_text()
    assert "| token (memory-free) |" in table and "| ELSLLM h_t |" in table and "| *chance* |" in table
    summary = summarize([out])
    assert "| token (memory-free) | " in summary and "| best h_t of the beta x layer grid | h_t beta=1 last" in summary
    with pytest.raises(ValueError, match="trained on env=DoorKey-5x5"):
        probe_study("Unlock", tmp_path / "y", policy=str(run_dir), lm="tiny", envs=2, steps=4)
    bad = run_script("recipes/probe.py", "--env", "Nope-1x1", "--out", tmp_path / "x")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "probe.py: error:" in bad.stderr


def test_the_heatmap_draws_the_beta_by_layer_grid(tmp_path):
    from elsllm_rl.probes.features import BELIEF_GRID
    from elsllm_rl.probes.report import write_heatmap

    def row(feature, score):
        return {"feature": feature, "target": "agent x", "metric": "R2", "score": score, "chance": 0.0}

    rows = [row(f"h_t beta={b:g} layer=1", 0.1 * i) for i, b in enumerate(BELIEF_GRID["beta"])]
    rows += [row("ELSLLM h_t" if b == 1.0 else f"h_t beta={b:g} layer=2", 0.5) for b in BELIEF_GRID["beta"]]
    assert write_heatmap(rows, tmp_path / "map.png", "title", num_layers=2) and (tmp_path / "map.png").is_file()
    assert not write_heatmap(rows[:2], tmp_path / "none.png", "title", num_layers=2)  # no full grid: nothing drawn


@pytest.mark.parametrize("bad", ["procgen:maze"])
def test_envs_without_a_latent_reader_are_refused(bad):
    pytest.importorskip("procgen")
    with pytest.raises(ValueError, match="latent"):
        collect_probe_data(bad, num_envs=1, steps=2)
