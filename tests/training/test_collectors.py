"""collector=local|ray: the Ray collector trains as MultiSyncCollector does (the same losses at
every iteration), and a dead worker stops the run with one clear error (on a local Ray instance)."""
from __future__ import annotations

import csv
import os
import pathlib
from types import SimpleNamespace

import pytest
import torch

from elsllm_rl.agents import get_agent
from elsllm_rl.agents.environment import make_agent_env
from elsllm_rl.run import load_config
from elsllm_rl.training.collectors import make_collector, ray_available

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = ["agent=elsllm", "lm=tiny", "window=8", "env_options={obs_mode: symbolic}", "num_envs=4", "rollout_len=8",
        "features=16", "minibatches=2", "epochs=1", "num_workers=2", "progress=false"]


def needs_ray(test):
    return pytest.mark.ray(pytest.mark.skipif(not ray_available(), reason="needs the ray extra")(test))


@pytest.fixture(scope="module")
def ray_instance():
    yield
    if ray_available():
        import ray

        ray.shutdown()


def _collector(cfg, net, frames):
    torch.manual_seed(0)
    with torch.no_grad():
        for p in net.actor.parameters():
            p.normal_()
    return make_collector(cfg, None, net.policy, net.actor, total_frames=frames, env_seed=0,
                          device=torch.device("cpu"))


def _train(args):
    from elsllm_rl.training.cli import main

    return main(args)


def _rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [{k: r[k] for k in ("frames", "loss_objective", "loss_critic", "entropy")} for r in csv.DictReader(f)]


@pytest.mark.long
@needs_ray
def test_recipe_on_ray_trains_as_on_multisync_and_a_dead_worker_is_reported(tmp_path, ray_instance):
    import ray

    from elsllm_rl.training.ppo import _batches as run_batches

    # equal losses and entropy at every iteration: the Ray workers collected the batches the
    # MultiSyncCollector's did, with the weights of each update. The local run goes first, so
    # its workers fork (the suite's start method) before Ray's threads run in this process.
    assert not ray.is_initialized()
    for kind in ("local", "ray"):
        assert _train([*TINY, "total_frames=96", f"collector={kind}", f"run_dir={tmp_path / kind}"]) == 0
    assert _rows(tmp_path / "local") == _rows(tmp_path / "ray")
    assert len({r["loss_objective"] for r in _rows(tmp_path / "ray")}) == 3
    # a worker killed: the run's error says the checkpoint is intact
    cfg = load_config([*TINY, "collector=ray", "num_workers=1"])
    net = get_agent("elsllm").build(make_agent_env(cfg, 2, 0), SimpleNamespace(**cfg))
    collector = _collector(cfg, net, 10 * 32)
    try:
        batch = next(iter(collector))
        assert batch.batch_size == torch.Size([1, 4, 8]) and torch.isfinite(batch[("next", "belief")]).all()
        ray.kill(collector.remote_collectors[0], no_restart=True)
        with pytest.raises(RuntimeError, match="a Ray collector worker died.*last checkpoint in RUN is intact"):
            for _ in run_batches(collector, 10 * 32, "RUN"):
                pass
    finally:
        collector.shutdown()


def test_a_local_ray_instance_takes_the_cores_this_process_may_run_on(monkeypatch):
    from elsllm_rl.training import collectors

    monkeypatch.setattr(collectors, "available_cores", lambda: 3)
    monkeypatch.setenv("RAY_worker_niceness", "15")  # recorded, so teardown restores the original
    monkeypatch.delenv("RAY_worker_niceness")
    local = collectors._ray_init_config({"ray_address": None})
    assert local["num_cpus"] == 3 and local["address"] is None
    assert os.environ["RAY_worker_niceness"] == "0"  # noqa: SIM112 (Ray reads this exact name)
    remote = collectors._ray_init_config({"ray_address": "ray://head:10001"})
    assert "num_cpus" not in remote and remote["address"] == "ray://head:10001"


def test_collector_config_errors():
    with pytest.raises(ValueError, match="collector must be one of local, ray"):
        load_config(["collector=dask"])
    if ray_available():
        with pytest.raises(ValueError, match="dtqn updates once per environment step"):
            load_config(["agent=dtqn", "collector=ray"])
        with pytest.raises(ValueError, match="ray_worker_cpus must be a number > 0"):
            load_config(["collector=ray", "ray_worker_cpus=0"])
        with pytest.raises(ValueError, match="ray_worker_memory must be null or a number of bytes"):
            load_config(["collector=ray", "ray_worker_memory=2GB"])


def test_an_agent_training_its_memory_in_the_policy_refuses_ray(tmp_path, capsys):
    code = _train(["agent=elsllm_train_input", "lm=tiny", "window=8", "env_options={obs_mode: symbolic}",
                   "num_envs=2", "num_workers=1", "collector=ray", "total_frames=32", f"run_dir={tmp_path / 'x'}"])
    assert code != 0
    err = capsys.readouterr().err
    assert "use num_workers=1 and collector=local" in err or "needs Ray" in err
