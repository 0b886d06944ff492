"""Training configuration: YAML defaults, per-task defaults, command-line overrides."""
from __future__ import annotations

import pathlib
from collections.abc import Sequence

import yaml

from elsllm_rl.envs.factory import resolve_env_id

__all__ = ["DEFAULT_CONFIG_DIR", "default_config", "load_config", "config_fingerprint", "RUN_ONLY_KEYS"]

DEFAULT_CONFIG_DIR = pathlib.Path(__file__).resolve().parents[2] / "recipes" / "configs"

#: keys that may differ between a run and its resumption (they do not change the model
#: or the optimisation): a resumed run may extend its budget or change its workers.
RUN_ONLY_KEYS = frozenset(
    {"total_frames", "run_dir", "resume", "checkpoint_every", "loggers", "progress", "threads", "num_workers"}
)


def default_config(config_dir: str | pathlib.Path | None = None) -> dict:
    """The values of ``train.yaml``, before per-task defaults and overrides."""
    config_dir = pathlib.Path(config_dir) if config_dir is not None else DEFAULT_CONFIG_DIR
    return yaml.safe_load((config_dir / "train.yaml").read_text())


def _parse_value(text: str):
    value = yaml.safe_load(text) if text != "" else None
    return value


def load_config(
    overrides: Sequence[str] = (), config_dir: str | pathlib.Path | None = None, base: dict | None = None
) -> dict:
    """Builds a run's configuration.

    ``train.yaml`` < ``tasks.yaml`` entry of the env < ``overrides`` (``key=value``
    strings, values parsed as YAML). An unknown key, a malformed override or a bad
    value raises ``ValueError`` naming it.

    Examples:
        >>> cfg = load_config(["agent=ppo", "env=Unlock", "seed=3"])
        >>> cfg["agent"], cfg["rollout_len"], cfg["lr"]
        ('ppo', 64, 0.0003)
    """
    config_dir = pathlib.Path(config_dir) if config_dir is not None else DEFAULT_CONFIG_DIR
    cfg = dict(base) if base is not None else default_config(config_dir)
    tasks = yaml.safe_load((config_dir / "tasks.yaml").read_text()) or {}
    parsed: dict = {}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not key=value")
        key, text = item.split("=", 1)
        key = key.strip().lstrip("+")
        if key not in cfg:
            raise ValueError(f"unknown config key {key!r}; known keys: {', '.join(sorted(cfg))}")
        parsed[key] = _parse_value(text)
    env_id = parsed.get("env", cfg["env"])
    short = resolve_env_id(str(env_id)).short_name
    for key, value in (tasks.get(short) or {}).items():
        if key not in cfg:
            raise ValueError(f"tasks.yaml sets unknown key {key!r} for {short}")
        cfg[key] = value
    cfg.update(parsed)
    _validate(cfg)
    return cfg


def _validate(cfg: dict) -> None:
    from elsllm_rl.agents import AGENTS

    if cfg["agent"] not in AGENTS:
        raise ValueError(f"unknown agent {cfg['agent']!r}; accepted: {', '.join(AGENTS)}")
    resolve_env_id(str(cfg["env"]))
    positive = ["total_frames", "num_envs", "num_workers", "rollout_len", "epochs", "minibatches", "features", "window"]
    for key in positive:
        if not isinstance(cfg[key], int) or cfg[key] < 1:
            raise ValueError(f"{key} must be a positive integer, got {cfg[key]!r}")
    if cfg["num_envs"] % cfg["num_workers"]:
        raise ValueError(f"num_envs={cfg['num_envs']} must be a multiple of num_workers={cfg['num_workers']}")
    frames = cfg["num_envs"] * cfg["rollout_len"]
    if frames % cfg["minibatches"]:
        raise ValueError(f"num_envs*rollout_len={frames} must be a multiple of minibatches={cfg['minibatches']}")
    if cfg["agent"] == "lstm_ppo" and cfg["num_envs"] % cfg["minibatches"]:
        raise ValueError("lstm_ppo samples whole env sequences: num_envs must be a multiple of minibatches")
    for key in ("lr", "gamma", "gae_lambda", "clip_eps", "vf_coef", "max_grad_norm", "beta", "helm_beta"):
        if not isinstance(cfg[key], (int, float)) or cfg[key] < 0:
            raise ValueError(f"{key} must be a number >= 0, got {cfg[key]!r}")
    if not isinstance(cfg["env_options"], dict):
        raise ValueError(f"env_options must be a mapping, got {cfg['env_options']!r}")


def config_fingerprint(cfg: dict) -> dict:
    """The part of a config a checkpoint must match to be resumed."""
    return {k: v for k, v in sorted(cfg.items()) if k not in RUN_ONLY_KEYS}
