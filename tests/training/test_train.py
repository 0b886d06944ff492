from __future__ import annotations

import csv
import json

import pytest
import torch

from elsllm_rl.modules import load_hf_model
from elsllm_rl.run import ConfigMismatchError, load_config
from elsllm_rl.training import train

TINY = [
    "env=DoorKey-5x5",
    "env_options={obs_mode: symbolic}",
    "lm=tiny",
    "window=16",
    "num_envs=4",
    "rollout_len=16",
    "minibatches=2",
    "epochs=2",
    "features=32",
    "lstm_hidden=32",
    "progress=false",
    "checkpoint_every=1",
]


def _cfg(tmp_path, *extra):
    return load_config([*TINY, f"run_dir={tmp_path / 'run'}", *extra])


def _rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("agent", ["elsllm", "ppo", "lstm_ppo", "helm"])
def test_every_agent_trains_a_few_hundred_frames(tmp_path, agent):
    cfg = _cfg(tmp_path, f"agent={agent}", "total_frames=192")
    summary = train(cfg)
    run = tmp_path / "run"
    rows = _rows(run)
    assert [int(r["frames"]) for r in rows] == [64, 128, 192]
    for col in ("frames", "fps", "episode_return", "episode_length", "success_rate", "loss_objective", "entropy", "lr"):
        assert col in rows[0]
    assert all(float(r["fps"]) > 0 for r in rows)
    assert all(torch.isfinite(torch.tensor(float(r["loss_critic"]))) for r in rows)
    saved = json.loads((run / "summary.json").read_text())
    for key in ("agent", "env", "seed", "frames", "final_return", "final_episode_length", "final_success_rate"):
        assert key in saved
    assert saved["agent"] == agent and saved["frames"] == 192 == summary["frames"]
    assert (run / "checkpoint.pt").is_file() and (run / "curves.png").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(("agent", "start"), [("elsllm", "spawn"), ("lstm_ppo", "fork")])
def test_multisync_collector_training(tmp_path, agent, start, request):
    if start == "spawn":  # what a user's run does: the workers' env factories and policy pickle
        request.getfixturevalue("spawn_start")
    summary = train(_cfg(tmp_path, f"agent={agent}", "num_workers=2", "total_frames=128"))
    assert summary["frames"] == 128
    assert len(_rows(tmp_path / "run")) == 2


def test_training_changes_the_policy_but_not_the_frozen_lm(tmp_path):
    lm = load_hf_model("tiny", 0)
    before = {k: v.clone() for k, v in lm.state_dict().items()}
    cfg = _cfg(tmp_path, "agent=elsllm", "total_frames=128")
    train(cfg)
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert not any(k.startswith("hf_model") or "embeddings" in k for k in state["policy"])
    after = lm.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not lm.training


def test_resume_continues_frames_and_optimiser(tmp_path):
    cfg = _cfg(tmp_path, "agent=ppo", "total_frames=128")
    train(cfg)
    first = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert first["frames"] == 128 and first["iteration"] == 2
    resumed = load_config([*TINY, "agent=ppo", "total_frames=256", f"resume={tmp_path / 'run'}"])
    summary = train(resumed)
    assert summary["frames"] == 256
    second = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert second["iteration"] == 4
    # the optimiser carried on: Adam's step count went on from the first run's
    steps_first = next(iter(first["optimizer"]["state"].values()))["step"]
    steps_second = next(iter(second["optimizer"]["state"].values()))["step"]
    assert steps_second == 2 * steps_first
    assert [int(r["frames"]) for r in _rows(tmp_path / "run")] == [64, 128, 192, 256]


def test_resume_keeps_only_checkpointed_rows(tmp_path):
    cfg = _cfg(tmp_path, "agent=ppo", "total_frames=192", "checkpoint_every=2")
    train(cfg)  # checkpoints at iteration 2 and at the end (3)
    run = tmp_path / "run"
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
    ckpt["iteration"], ckpt["frames"] = 2, 128  # as if killed after iteration 3 before its checkpoint
    torch.save(ckpt, run / "checkpoint.pt")
    train(load_config([*TINY, "agent=ppo", "total_frames=192", "checkpoint_every=2", f"resume={run}"]))
    assert [int(r["frames"]) for r in _rows(run)] == [64, 128, 192]


def test_mismatched_checkpoint_is_refused(tmp_path):
    train(_cfg(tmp_path, "agent=ppo", "total_frames=64"))
    with pytest.raises(ConfigMismatchError, match="lr: the run has 0.0001, asked 0.001"):
        load_config([*TINY, "agent=ppo", "lr=0.001", "total_frames=128", f"resume={tmp_path / 'run'}"])
    # the checkpoint itself is checked too: one written by another config is refused
    config = tmp_path / "run" / "config.json"
    config.write_text(config.read_text().replace('"lr": 0.0001', '"lr": 0.002'))
    with pytest.raises(ConfigMismatchError, match="lr"):
        train(load_config([*TINY, "agent=ppo", "total_frames=128", f"resume={tmp_path / 'run'}"]))
    with pytest.raises(FileExistsError, match="resume="):
        train(_cfg(tmp_path, "agent=ppo", "total_frames=64"))


def test_bad_config_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown config key 'lrr'"):
        load_config(["lrr=0.1"])
    with pytest.raises(ValueError, match="unknown agent 'sac'"):
        load_config(["agent=sac"])
    with pytest.raises(ValueError, match="unknown env id"):
        load_config(["env=Pong"])
    with pytest.raises(ValueError, match="num_envs"):
        load_config(["num_envs=0"])
    with pytest.raises(ValueError, match="not key=value"):
        load_config(["agent"])


def test_task_defaults_and_overrides():
    cfg = load_config(["env=Unlock"])
    assert (cfg["lr"], cfg["ent_coef"], cfg["rollout_len"]) == (3e-4, 0.01, 64)
    cfg = load_config(["env=MiniGrid-RedBlueDoors-6x6-v0", "rollout_len=16"])
    assert cfg["ent_coef_final"] == 0.0 and cfg["rollout_len"] == 16


def test_vit_encoder_option(tmp_path):
    summary = train(_cfg(tmp_path, "agent=ppo", "encoder=vit", "total_frames=64"))
    assert summary["frames"] == 64


def test_checkpoint_from_before_a_new_key_resumes_at_its_default(tmp_path):
    train(_cfg(tmp_path, "agent=ppo", "total_frames=64"))
    path = tmp_path / "run" / "checkpoint.pt"
    state = torch.load(path, weights_only=False)
    del state["config"]["encoder"]  # as written by a version without the key
    torch.save(state, path)
    summary = train(load_config([*TINY, "agent=ppo", "total_frames=128", f"resume={tmp_path / 'run'}"]))
    assert summary["frames"] == 128
    with pytest.raises(ConfigMismatchError, match="encoder"):
        train(load_config([*TINY, "agent=ppo", "encoder=vit", "total_frames=192", f"resume={tmp_path / 'run'}"]))


def test_sequence_minibatches_normalise_advantages_over_the_whole_batch():

    from elsllm_rl.agents import PPOHooks
    from elsllm_rl.agents.ablations import TrainedBeliefHooks
    from elsllm_rl.agents.actor_critic import ActorCritic
    from elsllm_rl.training.ppo import _normalized

    def net(recurrent, hooks):
        return ActorCritic(None, None, None, None, recurrent=recurrent, hooks=hooks)

    assert net(True, PPOHooks()).sequence_minibatches
    assert net(False, TrainedBeliefHooks(belief=None)).sequence_minibatches
    assert not net(False, PPOHooks()).sequence_minibatches
    adv = torch.zeros(4, 8, 1)
    adv[1, 3] = 5.0  # one rewarded step in one env sequence
    out = _normalized(adv)
    assert abs(float(out.mean())) < 1e-6 and abs(float(out.std()) - 1) < 1e-5
    # the other sequences keep their (small, equal) values: no per-minibatch blow-up
    assert torch.allclose(out[0], out[2]) and float(out[0].abs().max()) < 0.2


@pytest.mark.parametrize("agent", ["ppo", "elsllm", "lstm_ppo"])
def test_shared_trunk_loss_gives_the_two_operator_gradients(agent):
    from types import SimpleNamespace

    from torchrl.collectors import Collector
    from torchrl.modules import set_recurrent_mode
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from elsllm_rl.agents import get_agent, make_agent_env
    from elsllm_rl.training.ppo import make_ppo_loss

    cfg = load_config([f"agent={agent}", *TINY[:-1]])
    env = make_agent_env(cfg, 2, 0)
    net = get_agent(agent).build(env, SimpleNamespace(**cfg))
    collector = Collector(env, net.actor, frames_per_batch=32, total_frames=32, auto_register_policy_transforms=False)
    data = next(iter(collector)).reshape(2, -1)
    collector.shutdown()
    with torch.no_grad(), set_recurrent_mode(net.recurrent):
        GAE(gamma=0.99, lmbda=0.95, value_network=net.critic, average_gae=False, deactivate_vmap=net.recurrent)(data)
    kwargs = dict(clip_epsilon=0.2, entropy_coeff=0.01, critic_coeff=0.5, loss_critic_type="l2",
                  normalize_advantage=not net.recurrent)
    params = [p for p in net.operator.parameters() if p.requires_grad]

    def grads(loss_fn):
        for p in params:
            p.grad = None
        with set_recurrent_mode(net.recurrent):
            out = loss_fn(data.clone())
        (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]).backward()
        return [p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in params]

    two_operators = ClipPPOLoss(net.actor, net.critic, **kwargs)
    shared = make_ppo_loss({**cfg, "clip_eps": 0.2, "ent_coef": 0.01, "vf_coef": 0.5}, net)
    trunk = net.trunk
    reference = grads(two_operators)
    once = grads(lambda td: shared(trunk(td)))
    assert any(g.abs().sum() > 0 for g in once[:2])  # the trunk gets gradients
    for a, b in zip(reference, once, strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-4)


def test_settings_tuned_applies_the_sweeps_choice_for_the_agent(tmp_path):
    import shutil

    import yaml

    from elsllm_rl.run import config_dir

    configs = tmp_path / "configs"
    shutil.copytree(config_dir(), configs)
    (configs / "tuned.yaml").unlink(missing_ok=True)
    with pytest.raises(ValueError, match="tuned.yaml has no settings for agent 'ppo' yet"):
        load_config(["agent=ppo", "settings=tuned"], config_dir=configs)
    (configs / "tuned.yaml").write_text(yaml.safe_dump(
        {"ppo": {"minigrid": {"configuration": "common", "settings": {"lr": 2.5e-4, "rollout_len": 128}}}}))
    with pytest.raises(ValueError, match="no settings for task family of 'ppo' 'procgen' yet"):
        load_config(["agent=ppo", "env=procgen:maze", "settings=tuned"], config_dir=configs)
    helm = load_config(["agent=ppo", "env=Unlock"], config_dir=configs)
    tuned = load_config(["agent=ppo", "env=Unlock", "settings=tuned"], config_dir=configs)
    assert (helm["lr"], helm["rollout_len"]) == (3.0e-4, 64)  # HELM's Unlock settings (tasks.yaml)
    assert (tuned["lr"], tuned["rollout_len"]) == (2.5e-4, 128)  # the sweep's choice over them
    assert load_config(["agent=ppo", "settings=tuned", "lr=1e-3"], config_dir=configs)["lr"] == 1e-3
    with pytest.raises(ValueError, match="settings must be one of per_task, tuned"):
        load_config(["settings=best"], config_dir=configs)


def test_settings_tuned_follows_same_as_to_another_agents_choice(tmp_path):
    import shutil

    import yaml

    from elsllm_rl.run import config_dir

    configs = tmp_path / "configs"
    shutil.copytree(config_dir(), configs)
    entries = {"elsllm": {"minigrid": {"configuration": "common", "settings": {"lr": 7e-4, "epochs": 4}}},
               "elsllm_train_input": {"same_as": "elsllm"}}
    (configs / "tuned.yaml").write_text(yaml.safe_dump(entries))
    ablation = load_config(["agent=elsllm_train_input", "env=Unlock", "settings=tuned"], config_dir=configs)
    assert (ablation["lr"], ablation["epochs"]) == (7e-4, 4)  # ELSLLM's choice, not HELM's Unlock lr 3e-4
    assert load_config(["agent=elsllm_train_input", "env=Unlock"], config_dir=configs)["lr"] == 3.0e-4
    entries["elsllm_train_llm"] = {"same_as": "ppo"}  # ppo has no entry
    (configs / "tuned.yaml").write_text(yaml.safe_dump(entries))
    reached = r"no settings for agent 'ppo' yet \(reached by same_as from 'elsllm_train_llm'"
    with pytest.raises(ValueError, match=reached):
        load_config(["agent=elsllm_train_llm", "settings=tuned"], config_dir=configs)
    entries.update(ppo={"same_as": "elsllm_train_llm"})
    (configs / "tuned.yaml").write_text(yaml.safe_dump(entries))
    with pytest.raises(ValueError, match="same_as loops \\(elsllm_train_llm -> ppo -> elsllm_train_llm\\)"):
        load_config(["agent=elsllm_train_llm", "settings=tuned"], config_dir=configs)


def test_the_ablations_take_elsllms_tuned_settings():
    """The committed tuned.yaml: Figure 8's ablations run at ELSLLM's sweep choice."""
    keys = ["rollout_len", "epochs", "minibatches", "lr", "gae_lambda", "ent_coef"]
    elsllm = load_config(["agent=elsllm", "env=Unlock", "settings=tuned"])
    for agent in ("elsllm_train_input", "elsllm_train_llm"):
        cfg = load_config([f"agent={agent}", "env=Unlock", "settings=tuned"])
        assert [cfg[k] for k in keys] == [elsllm[k] for k in keys], agent


def _lstm_batch(cfg):
    from types import SimpleNamespace

    from torchrl.collectors import Collector

    from elsllm_rl.agents import get_agent, make_agent_env

    env = make_agent_env(cfg, 4, 0)
    net = get_agent(cfg["agent"]).build(env, SimpleNamespace(**cfg))
    collector = Collector(env, net.actor, frames_per_batch=64, total_frames=64, auto_register_policy_transforms=False)
    data = next(iter(collector)).reshape(4, -1)
    collector.shutdown()
    return net, data


@pytest.mark.parametrize("per_epoch, calls", [(True, 3), (False, 1)])
def test_gae_runs_before_every_epoch_or_once_per_batch(per_epoch, calls):
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.objectives.value import GAE

    from elsllm_rl.training.ppo import _update, make_ppo_loss

    cfg = load_config(["agent=lstm_ppo", *TINY[:-1], "epochs=3", f"gae_per_epoch={str(per_epoch).lower()}"])
    net, data = _lstm_batch(cfg)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=net.critic, average_gae=False, deactivate_vmap=True)
    seen = []

    def counting(td):
        seen.append(1)
        return gae(td)

    optimizer = torch.optim.AdamW(net.trainable_parameters(), lr=1e-3)
    buffer = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=32)
    _update(cfg, net, data, counting, make_ppo_loss(cfg, net), optimizer, buffer)
    assert len(seen) == calls


@pytest.mark.parametrize("mode, over_batch, in_loss", [("auto", True, False), ("batch", True, False),
                                                       ("minibatch", False, True), ("none", False, False)])
def test_advantage_norm_normalises_over_the_batch_per_minibatch_or_not_at_all(mode, over_batch, in_loss):
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.objectives.value import GAE

    from elsllm_rl.training.ppo import _update, make_ppo_loss

    cfg = load_config(["agent=lstm_ppo", *TINY[:-1], "epochs=1", f"advantage_norm={mode}"])
    net, data = _lstm_batch(cfg)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=net.critic, average_gae=False, deactivate_vmap=True)
    loss = make_ppo_loss(cfg, net)
    assert loss.normalize_advantage is in_loss
    optimizer = torch.optim.AdamW(net.trainable_parameters(), lr=0.0)  # the critic stays as GAE saw it
    _update(cfg, net, data, gae, loss, optimizer, ReplayBuffer(storage=LazyTensorStorage(64), batch_size=32))
    adv = data.get("advantage")
    normalised = abs(float(adv.mean())) < 1e-5 and abs(float(adv.std()) - 1) < 1e-4
    assert normalised is over_batch


def test_adam_eps_reaches_the_optimiser_and_bad_values_are_named(tmp_path):
    train(_cfg(tmp_path, "agent=ppo", "total_frames=64", "adam_eps=1e-5"))
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert state["optimizer"]["param_groups"][0]["eps"] == 1e-5
    with pytest.raises(ValueError, match="adam_eps must be a number > 0"):
        load_config(["adam_eps=0"])
    with pytest.raises(ValueError, match="advantage_norm must be one of auto, batch, minibatch, none"):
        load_config(["advantage_norm=epoch"])
    with pytest.raises(ValueError, match="gae_per_epoch must be true or false"):
        load_config(["gae_per_epoch=once"])


@pytest.mark.parametrize("variant", [["lstm_shared=false"], ["lstm_shared=false", "num_workers=2"],
                                     ["encoder=flat", "lstm_skip=false"], ["minibatch_cut=spans"]],
                         ids=["actor_and_critic_lstms", "actor_and_critic_lstms_two_workers", "flat_input",
                              "span_minibatches"])
def test_lstm_ppo_variants_train_and_resume(tmp_path, variant):
    """SB3-contrib RecurrentPPO's choices (issue 48): an LSTM each for actor and critic (the
    workers then run the critic's LSTM too), the flattened observation as the LSTM's input,
    minibatches cut as contiguous spans of the rollout."""
    summary = train(_cfg(tmp_path, "agent=lstm_ppo", "total_frames=64", *variant))
    assert summary["frames"] == 64
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    keys = "".join(state["policy"])
    if "lstm_shared=false" in variant:
        assert keys.count("weight_ih_l0") == 2
    if "encoder=flat" in variant:
        assert keys.count("weight_ih_l0") == 1
        assert not [k for k in state["policy"] if "encoder" in k and k.endswith((".weight", ".bias"))]  # no CNN
        assert state["policy"][next(k for k in state["policy"] if k.endswith("weight_ih_l0"))].shape[-1] == 147
    resumed = train(load_config([*TINY, "agent=lstm_ppo", "total_frames=128", *variant,
                                 f"resume={tmp_path / 'run'}"]))
    assert resumed["frames"] == 128


def test_span_minibatches_cut_the_env_major_batch_into_contiguous_spans():
    """SB3-contrib's RecurrentRolloutBuffer: env after env, rolled by a random offset, cut into
    equal contiguous spans; each span's ``is_init`` also marks where an env's sequence begins."""
    from tensordict import TensorDict

    from elsllm_rl.training.ppo import span_minibatches

    is_init = torch.zeros(3, 8, 1, dtype=torch.bool)
    is_init[1, 5] = True  # an episode start inside env 1's sequence
    data = TensorDict({"step": torch.arange(24).view(3, 8, 1), "is_init": is_init.clone()}, [3, 8])
    torch.manual_seed(0)
    offsets = set()
    for _ in range(6):
        spans = span_minibatches(data, 4)
        assert [tuple(s.shape) for s in spans] == [(1, 6)] * 4
        steps = torch.cat([s["step"].flatten() for s in spans])
        offsets.add(int(steps[0]))
        torch.testing.assert_close(steps, torch.arange(24).roll(-int(steps[0])))  # contiguous, every step once
        marked = torch.cat([s["is_init"].flatten() for s in spans])
        torch.testing.assert_close(marked, (steps % 8 == 0) | (steps == 13))
    assert len(offsets) > 1, "the offset is drawn afresh"
    assert torch.equal(data["is_init"], is_init), "the batch's own is_init is left as it was"
    with pytest.raises(ValueError, match="do not divide into 5 minibatches"):
        span_minibatches(data, 5)


def test_minibatch_cut_bad_values_are_named():
    with pytest.raises(ValueError, match="minibatch_cut must be one of sequences, spans"):
        load_config(["minibatch_cut=random"])
    with pytest.raises(ValueError, match="minibatch_cut must be sequences"):
        load_config(["agent=elsllm_train_input", "minibatch_cut=spans"])
