"""The extra loggers the recipe offers: TensorBoard, and W&B in offline mode."""
from __future__ import annotations

import pytest

from elsllm_rl.run import load_config
from elsllm_rl.training import train

TINY = [
    "agent=ppo", "env_options={obs_mode: symbolic}", "num_envs=2", "rollout_len=16", "minibatches=2", "epochs=1",
    "features=16", "progress=false", "total_frames=64",
]


def test_tensorboard_logger_writes_the_metrics(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "tb"
    train(load_config([*TINY, f"run_dir={run_dir}", "loggers=[tensorboard]"]))
    events = list(run_dir.rglob("events.out.tfevents.*"))
    assert len(events) == 1
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"frames", "fps", "loss_objective", "entropy"} <= set(tags)
    assert [e.step for e in acc.Scalars("frames")] == [32, 64]


def test_wandb_logger_in_offline_mode(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    run_dir = tmp_path / "wb"
    train(load_config([*TINY, f"run_dir={run_dir}", "loggers=[wandb]"]))
    runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    records = list(runs[0].glob("*.wandb"))
    assert len(records) == 1 and records[0].stat().st_size > 0


def test_unknown_logger_is_refused():
    with pytest.raises(ValueError, match="loggers must be a list of tensorboard, wandb, csv"):
        load_config(["loggers=[mlflowx]"])
