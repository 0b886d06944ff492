"""The controls of what pre-training buys: the random-weight LM and the zero belief."""
from __future__ import annotations

from types import SimpleNamespace

import torch
from torchrl.collectors import Collector

from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.modules import HopfieldRetrieval
from elsllm_rl.run import load_config
from elsllm_rl.training import train
from elsllm_rl.transforms import BeliefTransform

OPTS = ["lm=tiny", "window=8", "features=16", "env_options={obs_mode: symbolic}", "num_envs=2", "rollout_len=16",
        "minibatches=2", "epochs=1", "progress=false"]


def _belief(env):
    env.observation_spec  # builds the retrieval, once the token's size is known  # noqa: B018
    return next(t for t in env.transform.modules() if isinstance(t, BeliefTransform))


def _patterns(belief):
    return next(m for m in belief.kebse.modules() if isinstance(m, HopfieldRetrieval)).embeddings


def test_the_random_lm_differs_from_the_pretrained_one_is_frozen_and_reproducible_from_its_seed():
    cfg = load_config(["agent=elsllm_random_lm", *OPTS])
    random_lm = _belief(make_agent_env(cfg, 2, 0))
    pretrained = _belief(make_agent_env(load_config(["agent=elsllm", *OPTS]), 2, 0))
    weights = dict(random_lm.lm.hf_model.named_parameters())
    reference = dict(pretrained.lm.hf_model.named_parameters())
    assert weights.keys() == reference.keys()  # the same architecture
    assert not any(torch.equal(weights[k], reference[k]) for k in weights if k.endswith("dense.weight"))
    assert all(not p.requires_grad for p in weights.values()) and not random_lm.lm.hf_model.training
    random_lm.train()  # frozen whatever is asked
    assert not random_lm.lm.hf_model.training
    again = _belief(make_agent_env(cfg, 2, 0))
    assert all(torch.equal(p, dict(again.lm.hf_model.named_parameters())[k]) for k, p in weights.items())
    other = _belief(make_agent_env(load_config(["agent=elsllm_random_lm", "random_lm_seed=7", *OPTS]), 2, 0))
    assert not torch.equal(other.lm.hf_model.encoder.layer[0].output.dense.weight,
                           random_lm.lm.hf_model.encoder.layer[0].output.dense.weight)
    # the same retrieval: the pre-trained vocabulary as the Hopfield patterns, the same projection
    assert torch.equal(_patterns(random_lm), _patterns(pretrained))
    assert torch.equal(random_lm.projection.weight, pretrained.projection.weight)
    assert not torch.equal(_patterns(random_lm), random_lm.lm.input_embeddings)  # not the random model's own


def test_the_zero_belief_is_zero_and_its_weights_get_no_gradient(tmp_path):
    cfg = load_config(["agent=elsllm_zero_belief", *OPTS])
    env = make_agent_env(cfg, 2, 0)
    net = get_agent("elsllm_zero_belief").build(env, SimpleNamespace(**cfg))
    elsllm = get_agent("elsllm").build(make_agent_env(load_config(["agent=elsllm", *OPTS]), 2, 0),
                                       SimpleNamespace(**cfg))
    shapes = [p.shape for p in net.operator.parameters()]
    assert shapes == [p.shape for p in elsllm.operator.parameters()]  # ELSLLM's network, shape and width
    collector = Collector(env, net.policy, frames_per_batch=32, total_frames=32, auto_register_policy_transforms=False)
    data = next(iter(collector))
    collector.shutdown()
    assert float(data["belief"].abs().sum()) == 0.0
    out = net.operator(data.reshape(-1).clone())
    (out["logits"].sum() + out["state_value"].sum()).backward()
    width = cfg["features"]
    for head in (net.operator.get_policy_head(), net.operator.get_value_head()):
        first = next(m for m in head.modules() if isinstance(m, torch.nn.Linear))
        assert float(first.weight.grad[:, width:].abs().sum()) == 0.0  # the belief's columns
        assert float(first.weight.grad[:, :width].abs().sum()) > 0.0
    assert train(load_config(["agent=elsllm_zero_belief", *OPTS, "total_frames=64", f"run_dir={tmp_path}/z"]))[
        "frames"] == 64


def test_the_controls_take_elsllms_tuned_settings():
    keys = ["rollout_len", "epochs", "minibatches", "lr", "gae_lambda", "ent_coef"]
    elsllm = load_config(["agent=elsllm", "env=Unlock", "settings=tuned"])
    for agent in ("elsllm_random_lm", "elsllm_zero_belief"):
        cfg = load_config([f"agent={agent}", "env=Unlock", "settings=tuned"])
        assert [cfg[k] for k in keys] == [elsllm[k] for k in keys]
