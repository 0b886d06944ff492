"""Checkpoints (policy, optimiser, config, frame count, RNG states) and JSON files, written atomically."""
from __future__ import annotations

import json
import os
import pathlib
import random

import numpy as np
import torch

from elsllm_rl.run.config import ConfigMismatchError, config_differences

__all__ = ["CHECKPOINT_NAME", "ConfigMismatchError", "load_checkpoint", "rng_states", "save_checkpoint",
           "set_rng_states", "write_json"]

CHECKPOINT_NAME = "checkpoint.pt"


def rng_states() -> dict:
    """The torch, NumPy and Python RNG states (a checkpoint keeps them)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_states(state: dict) -> None:
    """Restores :func:`rng_states`."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def save_checkpoint(run_dir: pathlib.Path, state: dict) -> pathlib.Path:
    """Writes ``state`` to ``run_dir/checkpoint.pt`` (temp file, then rename: a kill
    during the write leaves the previous checkpoint intact)."""
    path = pathlib.Path(run_dir) / CHECKPOINT_NAME
    tmp = path.with_suffix(".pt.tmp")
    torch.save({**state, "rng": rng_states()}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(run_dir: pathlib.Path, cfg: dict | None = None) -> dict:
    """Loads a run's checkpoint (on the CPU) and, given ``cfg``, checks it was written by
    the same configuration.

    Keys that do not change the model or the optimisation (``total_frames``,
    ``num_workers``, logging) may differ; a key the checkpoint predates matches when
    ``cfg`` keeps its ``train.yaml`` default.

    Raises:
        FileNotFoundError: no checkpoint in ``run_dir``.
        ConfigMismatchError: the checkpoint's configuration differs; the message lists
            the keys.
    """
    path = pathlib.Path(run_dir) / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"resume={str(run_dir)!r}: no {CHECKPOINT_NAME} there")
    state = torch.load(path, weights_only=False, map_location="cpu")  # a GPU run resumes anywhere
    if cfg is None:
        return state
    diff = config_differences(state["config"], cfg)
    if diff:
        details = ", ".join(f"{k}: checkpoint {a!r} vs now {b!r}" for k, (a, b) in diff.items())
        raise ConfigMismatchError(f"checkpoint in {str(run_dir)!r} is from another config ({details})")
    return state


def write_json(path: pathlib.Path, obj: dict) -> None:
    """``obj`` as indented, key-sorted JSON at ``path`` (temp file, then rename)."""
    path = pathlib.Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=float) + "\n")
    os.replace(tmp, path)
