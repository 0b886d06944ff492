from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from torchrl.collectors import Collector

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.run import load_config
from elsllm_rl.training import train

OPTS = ["env=RandomMaze", "env_options={illegal_move: stay, max_steps: 13}", "lm=tiny", "window=8",
        "features=16", "train_input_hidden=16"]


def _net(agent):
    cfg = load_config([f"agent={agent}", *OPTS])
    env = make_agent_env(cfg, 3, 0)
    return cfg, env, get_agent(agent).build(env, SimpleNamespace(**cfg))


@pytest.mark.parametrize("agent", ["elsllm_train_input", "elsllm_train_llm"])
def test_learner_recompute_equals_collection(agent):
    cfg, env, net = _net(agent)
    collector = Collector(
        env, net.policy, frames_per_batch=3 * 20, total_frames=3 * 40, auto_register_policy_transforms=False
    )
    batches = list(collector)
    collector.shutdown()
    assert (batches[0]["episode_length"] >= cfg["window"]).any(), "needs window re-encodes"
    with torch.no_grad():
        first, nxt = net.hooks.beliefs(batches[0], None)
        torch.testing.assert_close(first, batches[0]["belief"], atol=1e-4, rtol=0)
        same = ~batches[0]["next", "done"][..., 0]
        torch.testing.assert_close(
            nxt[:, :-1][same[:, :-1]], batches[0]["belief"][:, 1:][same[:, :-1]], atol=1e-4, rtol=0
        )
        torch.testing.assert_close(nxt[:, -1][same[:, -1]], batches[1]["belief"][:, 0][same[:, -1]], atol=1e-4, rtol=0)
        prefix = batches[0]["token"][:, -(cfg["window"] - 1) :]
        second, _ = net.hooks.beliefs(batches[1], prefix)
        torch.testing.assert_close(second, batches[1]["belief"], atol=1e-4, rtol=0)


@pytest.mark.parametrize("agent", ["elsllm_train_input", "elsllm_train_llm"])
def test_gradients_reach_exactly_what_each_variant_trains(agent):
    cfg, env, net = _net(agent)
    collector = Collector(
        env, net.policy, frames_per_batch=3 * 12, total_frames=3 * 12, auto_register_policy_transforms=False
    )
    data = next(iter(collector))
    collector.shutdown()
    root, _ = net.hooks.beliefs(data, None)
    data.set("belief", root)
    out = net.actor(data.clone(False))
    out["logits"].sum().backward()
    memory = net.hooks.belief
    lm_params = list(memory.lm.hf_model.parameters())
    if agent == "elsllm_train_input":
        assert all(p.grad is not None for p in memory.input_map.parameters())
        assert all(p.grad is None and not p.requires_grad for p in lm_params)
    else:
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in lm_params)
        assert list(memory.input_map.parameters()) == []  # the JLP is a buffer
    assert all(p.grad is not None for p in net.operator.get_policy_operator().parameters() if p.requires_grad)


def test_training_keeps_the_frozen_parts_bit_identical(tmp_path):
    from elsllm_rl.modules import load_hf_model

    frozen = load_hf_model("tiny", 0)
    before = {k: v.clone() for k, v in frozen.state_dict().items()}
    common = [*OPTS, "num_envs=2", "rollout_len=16", "minibatches=2", "epochs=1", "progress=false"]
    train(load_config(["agent=elsllm_train_input", *common, "total_frames=64", f"run_dir={tmp_path / 'a'}"]))
    assert all(torch.equal(before[k], v) for k, v in frozen.state_dict().items())
    ckpt = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=False)
    assert ckpt["trained_belief"] and all(k.startswith("input_map") for k in ckpt["trained_belief"])
    # TrainLLM: its LM trains and is saved; the projection P is never changed
    cfg = load_config(["agent=elsllm_train_llm", *common, "total_frames=64", f"run_dir={tmp_path / 'b'}"])
    _, env, net = _net("elsllm_train_llm")
    p0 = net.hooks.belief.input_map.jlp.weight.clone()
    train(cfg)
    ckpt = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=False)
    assert any(k.startswith("lm.hf_model") for k in ckpt["trained_belief"])
    assert not any("jlp" in k for k in ckpt["trained_belief"])  # a buffer, rebuilt from its seed
    _, _, again = _net("elsllm_train_llm")
    assert torch.equal(again.hooks.belief.input_map.jlp.weight, p0)
    resumed = load_config(["agent=elsllm_train_llm", *common, "total_frames=96", f"resume={tmp_path / 'b'}"])
    assert train(resumed)["frames"] == 96
