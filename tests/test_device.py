"""device=: where the frozen LM, the retrieval and the learner live.

No GPU is needed: moves are checked with the ``meta`` device (every tensor must follow,
none may stay behind on the CPU), and the end-to-end runs take every device this machine
has (the CPU here; the GPU too where there is one).
"""
from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from elsllm_rl import ActionObservationToken, BeliefTransform, make_env
from elsllm_rl.agents import get_agent, make_agent_env
from elsllm_rl.device import collector_devices, resolve_device
from elsllm_rl.modules.lm.language_model import FrozenLanguageModel, LanguageModel
from elsllm_rl.modules.lm.loading import load_hf_model
from elsllm_rl.run import load_config
from elsllm_rl.run.config import RUN_ONLY_KEYS
from tests.scripts import run_script

META = torch.device("meta")
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def misplaced(module: torch.nn.Module, device: torch.device) -> list[str]:
    """Names of the parameters, buffers and kernel tensors of ``module`` not on ``device``."""
    wrong = [n for n, t in [*module.named_parameters(), *module.named_buffers()] if t.device != device]
    for name, sub in module.named_modules():
        if isinstance(sub, LanguageModel):
            wrong += [f"{name}.kernel.{n}" for n, t in sub.kernel.tensors().items() if t.device != device]
    return wrong


def _belief_env(**kwargs):
    env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic", seed=0)
    env.append_transform(ActionObservationToken())
    belief = BeliefTransform(lm="tiny", window=8, **kwargs)
    env.append_transform(belief)
    return env, belief


# ---------------------------------------------------------------- resolve_device
def test_resolve_device_spellings(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(None) == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    with pytest.raises(ValueError, match="no GPU is visible to torch"):
        resolve_device("cuda")
    with pytest.raises(ValueError, match="no GPU is visible"):
        resolve_device("cuda:1")
    for bad in ("tpu", "gpu", "meta", ""):
        with pytest.raises(ValueError, match="is not a device; accepted: cpu, cuda"):
            resolve_device(bad)


def test_collector_devices():
    assert collector_devices(torch.device("cpu")) == {}
    assert collector_devices(torch.device("cuda", 0)) == {
        "env_device": "cpu", "policy_device": torch.device("cuda", 0), "storing_device": torch.device("cuda", 0),
    }


def test_config_checks_device(monkeypatch):
    assert load_config([])["device"] == "cpu"
    assert "device" in RUN_ONLY_KEYS  # a run trained on a GPU may resume on the CPU and back
    with pytest.raises(ValueError, match="device='tpu' is not a device"):
        load_config(["device=tpu"])
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="no GPU is visible"):
        load_config(["device=cuda"])
    assert load_config(["device=auto", "num_workers=2"])["device"] == "auto"  # auto is the CPU here


# ---------------------------------------------------------------- moves reach every tensor
def test_belief_transform_move_reaches_every_tensor():
    env, belief = _belief_env()
    env.rollout(3)  # caches allocated and filled
    assert belief.device == torch.device("cpu")
    belief.to(META)
    assert belief.device == META
    assert misplaced(belief.kebse, META) == []
    assert belief.lm.kernel.cache.keys[0].shape[0] == 2  # the per-env caches moved, not dropped
    # the process-wide cached frozen model is not moved in place: other users keep it on the CPU
    assert next(load_hf_model("tiny", 0).parameters()).device == torch.device("cpu")


def test_frozen_lm_owned_model_moves_with_it():
    from elsllm_rl.modules.lm.loading import build_random_lm

    lm = FrozenLanguageModel("tiny", window=8, model=build_random_lm("tiny"))
    lm.allocate(3)
    lm.to(META)
    assert lm.device == META
    assert misplaced(lm, META) == []


def test_int8_lm_refuses_to_leave_the_cpu():
    lm = FrozenLanguageModel("tiny", window=8, lm_dtype="int8")
    with pytest.raises(ValueError, match="int8' runs on the CPU only"):
        lm.to(META)


@pytest.mark.parametrize("agent", ["elsllm", "ppo", "lstm_ppo", "elsllm_train_input", "elsllm_train_llm"])
def test_actor_critic_to_moves_the_learner(agent):
    cfg = load_config([f"agent={agent}", "lm=tiny", "window=8", "env_options={obs_mode: symbolic}"])
    env = make_agent_env(cfg, 2, 0)
    net = get_agent(agent).build(env, SimpleNamespace(**cfg))
    net.to(META)
    assert misplaced(net.operator, META) == []
    if hasattr(net.hooks, "belief"):  # the ablations' LM, trained or frozen, goes with the learner
        assert misplaced(net.hooks.belief, META) == []


# ---------------------------------------------------------------- end to end on each device
@pytest.mark.parametrize("device", DEVICES)
def test_training_env_belief_runs_on_the_device(device):
    cfg = load_config(["agent=elsllm", "lm=tiny", "window=8", f"device={device}", "env_options={obs_mode: symbolic}"])
    env = make_agent_env(cfg, 2, 0)
    belief = next(t for t in env.transform if isinstance(t, BeliefTransform))
    td = env.rollout(4)
    assert belief.device == resolve_device(device)
    assert misplaced(belief.kebse, resolve_device(device)) == []
    assert td["next", "belief"].device == torch.device("cpu")  # back beside the env's observations


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("agent", ["elsllm", "dtqn"])
def test_train_on_device_and_evaluate_on_cpu(tmp_path, device, agent):
    from elsllm_rl.evaluation.trained_agent import load_trained_agent
    from elsllm_rl.training import train

    extra = ["dtqn_prefill=32", "dtqn_context=4", "dtqn_buffer=1000", "dtqn_updates_per_step=0.05"] if agent == "dtqn" \
        else ["epochs=1", "minibatches=2"]
    cfg = load_config([
        f"agent={agent}", "lm=tiny", "window=8", f"device={device}", "env_options={obs_mode: symbolic}",
        "num_envs=2", "rollout_len=16", "total_frames=64", "progress=false", f"run_dir={tmp_path / 'run'}", *extra,
    ])
    summary = train(cfg)
    assert summary["frames"] == 64
    trained = load_trained_agent(tmp_path / "run", num_envs=2)
    assert trained.config["device"] == "cpu"
    assert all(p.device == torch.device("cpu") for p in trained.policy.parameters())


def test_gpu_bench_script_runs(tmp_path):
    """bench/belief_device.py (run where a GPU is lent) works; on the CPU it writes nothing."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "benchmarks.md").read_text()
    res = run_script("bench/belief_device.py", "--device", "cpu", "--envs", "2", "--window", "8")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "| 2 | " in res.stdout and "cpu float32 / CPU" in res.stdout
    assert (root / "docs" / "benchmarks.md").read_text() == doc
