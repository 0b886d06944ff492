from __future__ import annotations

import json
import pathlib
from types import SimpleNamespace

import pytest
import torch
from torchrl.objectives import HardUpdate

from elsllm_rl.agents import dtqn
from elsllm_rl.agents.dtqn_loss import DTQNLoss
from elsllm_rl.envs import make_env
from elsllm_rl.run import load_config
from elsllm_rl.training import train
from elsllm_rl.training.dtqn import exploration_frames, planned_updates
from elsllm_rl.training.slice_replay import make_slice_buffer, sample_slices
from tests.scripts import run_script

SMALL = {"dtqn_context": 6, "dtqn_dim": 16, "dtqn_layers": 1, "dtqn_heads": 2, "dtqn_obs_embed": 2,
         "dtqn_gating": "residual", "dtqn_eps_start": 1.0, "dtqn_eps_end": 0.1, "dtqn_eps_fraction": 0.1,
         "total_frames": 1000, "dtqn_prefill": 0, "gamma": 0.99, "dtqn_double_q": True}


def _env_and_agent(num_envs=3, **kw):
    cfg = SimpleNamespace(**{**SMALL, **kw})
    env = make_env("RandomMaze", num_envs=num_envs, seed=0)
    for t in dtqn.env_transforms(cfg):
        env.append_transform(t)
    return env, dtqn.build(env, cfg), cfg


def test_acting_context_is_the_episode_so_far():
    env, agent, cfg = _env_and_agent()
    data = env.rollout(20, agent.policy, break_when_any_done=False)
    done = data["next", "done"].squeeze(-1)
    assert done.any()
    with torch.no_grad():
        for i in range(3):
            start = 0
            for t in range(20):
                frames = data["observation"][i, max(start, t - cfg.dtqn_context + 1) : t + 1][None]
                q = agent.net(frames, torch.ones(frames.shape[:2], dtype=torch.bool))[0, -1]
                torch.testing.assert_close(data["action_value"][i, t], q, atol=1e-5, rtol=1e-5)
                if done[i, t]:
                    start = t + 1


def test_epsilon_schedule_is_the_reference_codes_by_default_and_linear_on_request():
    _, agent, _ = _env_and_agent()
    assert agent.eps_schedule == "geometric" and agent.eps_duration == 100  # 10% of 1000 frames
    assert agent.set_exploration(0) == 1.0 and float(agent.exploration.eps) == 1.0
    # the reference's LinearAnneal, stepped as its run.py steps it (tests/fixtures/dtqn records it)
    val = 1.0
    for _ in range(250):
        val = max(0.1, val - (val - 0.1) / 100)
    torch.testing.assert_close(agent.set_exploration(250), val, atol=1e-9, rtol=0)
    _, linear, _ = _env_and_agent(dtqn_eps_schedule="linear")
    torch.testing.assert_close(linear.set_exploration(50), 0.55, atol=1e-6, rtol=0)
    assert abs(linear.set_exploration(550) - 0.1) < 1e-9


def test_epsilon_anneals_over_the_frames_after_the_prefill():
    _, agent, _ = _env_and_agent(total_frames=1200, dtqn_prefill=200, dtqn_eps_schedule="linear")
    assert agent.set_exploration(exploration_frames(0, 200, 200)) == 1.0  # the prefill leaves epsilon at its start
    # half of the 10% of the 1000 learning frames
    torch.testing.assert_close(agent.set_exploration(exploration_frames(0, 250, 200)), 0.55, atol=1e-6, rtol=0)


def test_target_network_is_copied_every_interval():
    _, agent, _ = _env_and_agent()
    loss = DTQNLoss(agent.sequence_q)
    updater = HardUpdate(loss, value_network_update_interval=3)
    pairs = [
        (a, b)
        for a, b in zip(
            loss.value_network_params.values(True, True), loss.target_value_network_params.values(True, True)
        )
        if a.requires_grad
    ]
    with torch.no_grad():
        for a, _ in pairs:
            a.add_(1.0)  # as an optimiser step would
    updater.step()
    updater.step()
    assert not any(torch.equal(a, b) for a, b in pairs)
    updater.step()
    assert all(torch.equal(a, b) for a, b in pairs)


def test_slices_never_cross_an_episode_start():
    env, agent, cfg = _env_and_agent(num_envs=4)
    from torchrl.collectors import Collector

    collector = Collector(
        env, agent.policy, frames_per_batch=4 * 15, total_frames=4 * 15 * 3, auto_register_policy_transforms=False
    )
    buffer = make_slice_buffer(10_000, cfg.dtqn_context, 64)
    for data in collector:
        flat = data.reshape(-1)
        flat.set("episode_step", flat.get("episode_length").reshape(-1))
        buffer.extend(flat)
    collector.shutdown()
    saw_short = False
    for _ in range(5):
        batch = sample_slices(buffer)
        assert batch.shape == (64, cfg.dtqn_context)
        mask = batch["collector", "mask"]
        steps, traj = batch["episode_step"], batch["collector", "traj_ids"]
        for b in range(64):
            n = int(mask[b].sum())
            assert mask[b, :n].all() and not mask[b, n:].any()  # real steps first
            assert (traj[b, :n] == traj[b, 0]).all()  # one episode per slice
            assert (steps[b, 1:n] - steps[b, : n - 1] == 1).all()  # consecutive steps
            saw_short |= n < cfg.dtqn_context
        # a step whose episode continues has its next observation at the next position
        nxt_obs, obs = batch["next", "observation"][:, :-1], batch["observation"][:, 1:]
        both = mask[:, 1:]
        assert torch.equal(nxt_obs[both], obs[both])
    assert saw_short, "short episodes must appear as short slices"


def test_dtqn_trains_and_writes_the_run_files(tmp_path):
    cfg = load_config(
        [
            "agent=dtqn",
            "env=DoorKey-5x5",
            "env_options={obs_mode: symbolic}",
            "num_envs=2",
            "rollout_len=8",
            "total_frames=96",
            "dtqn_prefill=32",
            "dtqn_context=6",
            "dtqn_dim=16",
            "dtqn_heads=2",
            "dtqn_batch=4",
            "dtqn_target_update_frames=40",
            f"run_dir={tmp_path / 'run'}",
            "progress=false",
        ]
    )
    summary = train(cfg)
    assert summary["frames"] == 96
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    table = [dict(zip(header, row.split(","))) for row in rows[1:]]
    last = table[-1]
    assert float(last["loss_objective"]) >= 0 and float(last["epsilon"]) < 1.0
    # the random prefill (32 frames, two 16-frame batches) does not advance epsilon
    assert [float(r["epsilon"]) for r in table if int(r["frames"]) <= 32] == [1.0, 1.0]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["agent"] == "dtqn"
    resumed = load_config(
        [
            *[
                f"{k}"
                for k in [
                    "agent=dtqn",
                    "env=DoorKey-5x5",
                    "env_options={obs_mode: symbolic}",
                    "num_envs=2",
                    "rollout_len=8",
                    "dtqn_prefill=32",
                    "dtqn_context=6",
                    "dtqn_dim=16",
                    "dtqn_heads=2",
                    "dtqn_batch=4",
                    "dtqn_target_update_frames=40",
                    "progress=false",
                ]
            ],
            "total_frames=128",
            f"resume={tmp_path / 'run'}",
        ]
    )
    assert train(resumed)["frames"] == 128


def test_a_target_interval_the_run_never_reaches_is_warned(tmp_path, caplog):
    cfg = load_config(
        [
            "agent=dtqn",
            "env=DoorKey-5x5",
            "env_options={obs_mode: symbolic}",
            "num_envs=2",
            "rollout_len=8",
            "total_frames=32",
            "dtqn_prefill=16",
            "dtqn_context=4",
            "dtqn_dim=16",
            "dtqn_heads=2",
            "dtqn_batch=2",
            "dtqn_updates_per_step=0.25",
            "dtqn_target_update_frames=40",
            f"run_dir={tmp_path / 'run'}",
            "progress=false",
        ]
    )
    assert planned_updates(cfg) == 4
    with caplog.at_level("WARNING", logger="elsllm_rl.training.dtqn"):
        train(cfg)
    assert "target network is never refreshed" in caplog.text
    assert "dtqn_target_update_frames=40 is 10 updates (at dtqn_updates_per_step=0.25)" in caplog.text


def test_double_q_targets_value_the_online_argmax_with_the_target_network():
    env, agent, _ = _env_and_agent(num_envs=2)
    data = env.rollout(5, agent.policy, break_when_any_done=False)  # [2, 5]
    mask = torch.ones(data.shape, dtype=torch.bool)
    data.set(("collector", "mask"), mask)
    torch.manual_seed(1)
    losses = {double: DTQNLoss(agent.sequence_q, gamma=0.9, double=double) for double in (False, True)}
    with torch.no_grad():  # the same target parameters in both, different from the online ones
        noisy = [p + 0.1 * torch.randn_like(p) for p in losses[False].target_value_network_params.values(True, True)]
        for loss in losses.values():
            for p, q in zip(loss.target_value_network_params.values(True, True), noisy):
                p.copy_(q)
        nxt_obs = data["next", "observation"]
        online_next = agent.net(nxt_obs, mask)
        with losses[True].target_value_network_params.to_module(losses[True].value_network):
            target_next = losses[True].value_network.net(nxt_obs, mask)
        q_taken = agent.net(data["observation"], mask).gather(-1, data["action"].long().unsqueeze(-1)).squeeze(-1)
    assert not torch.equal(online_next.argmax(-1), target_next.argmax(-1)), "the networks must disagree somewhere"
    reward = data["next", "reward"].reshape(mask.shape)
    alive = 1.0 - data["next", "terminated"].reshape(mask.shape).float()
    for double, q_next in (
        (True, target_next.gather(-1, online_next.argmax(-1, keepdim=True)).squeeze(-1)),
        (False, target_next.max(-1).values),
    ):
        expected = ((q_taken - (reward + 0.9 * alive * q_next)) ** 2).mean()
        torch.testing.assert_close(losses[double](data.clone())["loss"].detach(), expected)


def test_the_replay_buffer_is_checkpointed_and_restored_with_fresh_trajectory_ids(tmp_path):
    from elsllm_rl.training.slice_replay import load_replay, replay_state

    keys = [
        "agent=dtqn",
        "env=DoorKey-5x5",
        "env_options={obs_mode: symbolic}",
        "num_envs=2",
        "rollout_len=8",
        "dtqn_prefill=16",
        "dtqn_context=6",
        "dtqn_dim=16",
        "dtqn_heads=2",
        "dtqn_batch=4",
        "dtqn_target_update_frames=40",
        "progress=false",
        "checkpoint_every=1",
    ]
    train(load_config([*keys, "total_frames=48", f"run_dir={tmp_path / 'run'}"]))
    saved = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["replay"]
    assert saved["data"].shape == (48,) and saved["next_traj_id"] == 2  # 2 envs, no episode ended yet
    train(load_config([*keys, "total_frames=80", f"resume={tmp_path / 'run'}"]))
    again = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["replay"]
    assert again["data"].shape == (80,)  # the first 48 steps kept, in place, 32 new ones after them
    assert (again["data"][:48] == saved["data"]).all()
    new_ids = again["data"]["collector", "traj_ids"][48:]
    assert int(new_ids.min()) >= 2  # the resumed envs' trajectories are not taken for the old ones
    # a round trip through an empty buffer: same steps, same write position
    buffer = make_slice_buffer(100, 6, 4)
    assert load_replay(buffer, again) == again["next_traj_id"]
    assert len(buffer) == 80 and buffer.writer.state_dict()["_cursor"] == 80
    assert (replay_state(buffer)["data"] == again["data"]).all()


def test_the_checkpoint_bench_runs_small_and_writes_nothing():
    """bench/dtqn_checkpoint.py (its table is in docs/benchmarks.md) with --no-doc."""
    res = run_script("bench/dtqn_checkpoint.py", "--steps", "500", "--repeats", "1", "--no-doc")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "| 500 | 0 |" in res.stdout


def test_greedy_evaluations_at_their_cadence_are_logged_and_summarised(tmp_path):
    cfg = load_config(
        [
            # episodes of 20 steps at most, so that the untrained greedy policy's time-outs are short
            "agent=dtqn", "env=DoorKey-5x5", "env_options={obs_mode: symbolic, max_steps: 20}", "num_envs=2",
            "rollout_len=8", "total_frames=64", "dtqn_prefill=16", "dtqn_context=4", "dtqn_dim=16", "dtqn_heads=2",
            "dtqn_batch=2", "dtqn_target_update_frames=40", "dtqn_eval_every=32", "dtqn_eval_episodes=2",
            "final_window=20", "dtqn_buffer=512",
            f"run_dir={tmp_path / 'run'}", "progress=false",
        ]
    )
    summary = train(cfg)
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    table = [dict(zip(header, row.split(","))) for row in rows[1:]]
    evaluated = [int(r["frames"]) for r in table if r["eval_return"] != ""]
    assert evaluated == [32, 64]  # every 32 frames, whatever the batch (16 frames)
    # the evaluation at 32 frames is outside the final 20 frames' window; the one at 64 is in it
    assert summary["final_eval_episodes"] == 2 and 0.0 <= summary["final_eval_success_rate"] <= 1.0
    assert "final_return" in summary  # the training episodes' figure stays beside it


def test_the_default_protocol_is_the_reference_codes():
    # kevslinger/DTQN@9f8d72b run.py: --num-steps' anneal LinearAnneal(1.0, 0.1, num_steps // 10),
    # prepopulate(agent, 50_000, ...), --tuf 10_000, --buf-size 500_000, --context 50, --lr 3e-4,
    # --batch 32, --eval-frequency 5_000, --eval-episodes 10, one agent.train() per env step
    cfg = load_config(["agent=dtqn"])
    assert (cfg["dtqn_eps_start"], cfg["dtqn_eps_end"], cfg["dtqn_eps_fraction"], cfg["dtqn_eps_schedule"]) == (
        1.0, 0.1, 0.1, "geometric")
    assert (cfg["dtqn_prefill"], cfg["dtqn_target_update_frames"], cfg["dtqn_buffer"], cfg["dtqn_context"]) == (
        50_000, 10_000, 500_000, 50)
    assert (cfg["dtqn_lr"], cfg["dtqn_batch"], cfg["dtqn_updates_per_step"]) == (3e-4, 32, 1.0)
    assert (cfg["dtqn_eval_every"], cfg["dtqn_eval_episodes"]) == (5000, 10)
    # the sweep's choice (what Figure 6's committed runs used) keeps its linear schedule by name
    assert load_config(["agent=dtqn", "settings=tuned"])["dtqn_eps_schedule"] == "linear"


def test_epsilon_equals_the_reference_codes_values_over_its_steps():
    fixture = json.loads((pathlib.Path(__file__).parents[1] / "fixtures" / "dtqn" / "epsilon.json").read_text())
    # run.py: LinearAnneal(1.0, 0.1, num_steps // 10) over the num_steps after the prefill
    _, agent, _ = _env_and_agent(total_frames=fixture["num_steps"], dtqn_eps_schedule="geometric")
    assert agent.eps_duration == fixture["duration"]
    for step, value in fixture["epsilon"].items():
        assert abs(agent.set_exploration(int(step)) - value) < 1e-9, step


@pytest.mark.parametrize("gate", ["res", "gru"])
def test_the_reference_network_gives_the_reference_codes_q_values_on_its_weights(gate):
    from elsllm_rl.modules.dtqn import ReferenceDTQNetwork

    fixture = torch.load(pathlib.Path(__file__).parents[1] / "fixtures" / "dtqn" / f"network_{gate}.pt")
    net = ReferenceDTQNetwork((7, 7, 3), 0, torch.tensor([10, 5, 2]), num_actions=7, context=6, dim=16, layers=2,
                              heads=2, obs_embed=4, gating={"res": "residual", "gru": "gru"}[gate]).eval()
    net.load_reference_state_dict(fixture["state_dict"])
    obs = fixture["obs"].reshape(3, 6, 7, 7, 3)
    with torch.no_grad():
        q = net(obs, torch.ones(3, 6, dtype=torch.bool))
        # a 4-step episode padded after its real steps, as a replayed slice is: its real positions
        # equal the reference's on the 4 steps alone
        mask = torch.tensor([[True] * 4 + [False] * 2])
        q_short = net(fixture["short"].reshape(1, 6, 7, 7, 3), mask)[:, :4]
    torch.testing.assert_close(q, fixture["q_full"], atol=1e-5, rtol=0)
    torch.testing.assert_close(q_short, fixture["q_short"], atol=1e-5, rtol=0)


def test_the_loss_equals_the_reference_agents_on_a_fixed_batch():
    from tensordict import TensorDict

    from elsllm_rl.modules.dtqn import DTQNSequenceQ, ReferenceDTQNetwork

    fixture = torch.load(pathlib.Path(__file__).parents[1] / "fixtures" / "dtqn" / "loss.pt")

    def net(state):
        n = ReferenceDTQNetwork((7, 7, 3), 0, torch.tensor([10, 5, 2]), num_actions=7, context=6, dim=16, layers=2,
                                heads=2, obs_embed=4)
        n.load_reference_state_dict(state)
        return DTQNSequenceQ(n)

    loss = DTQNLoss(net(fixture["policy"]), gamma=fixture["gamma"], double=True)
    loss.target_value_network_params.data.update_(TensorDict.from_module(net(fixture["target"])).data)
    b, t = fixture["actions"].shape
    batch = TensorDict({
        "observation": fixture["obss"].reshape(b, t, 7, 7, 3),
        "action": fixture["actions"],
        ("collector", "mask"): torch.ones(b, t, dtype=torch.bool),
        ("next", "observation"): fixture["next_obss"].reshape(b, t, 7, 7, 3),
        ("next", "reward"): fixture["rewards"][..., None],
        ("next", "terminated"): fixture["dones"].bool()[..., None],
    }, batch_size=[b, t])
    # the reference's mean squared TD error over every position (Double-Q targets), on full slices
    assert abs(float(loss(batch)["loss"]) - fixture["loss"]) < 1e-6
