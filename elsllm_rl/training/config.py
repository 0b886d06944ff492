"""Training configuration: YAML defaults, per-task defaults, command-line overrides."""
from __future__ import annotations

import pathlib
from collections.abc import Sequence

import yaml

from elsllm_rl.envs.factory import check_env_options, resolve_env_id

__all__ = ["DEFAULT_CONFIG_DIR", "RUN_ONLY_KEYS", "config_fingerprint", "default_config", "load_config"]

DEFAULT_CONFIG_DIR = pathlib.Path(__file__).resolve().parents[2] / "recipes" / "configs"

#: keys that may differ between a run and its resumption (they do not change the model
#: or the optimisation): a resumed run may extend its budget or change its workers.
RUN_ONLY_KEYS = frozenset(
    {"total_frames", "run_dir", "resume", "checkpoint_every", "loggers", "progress", "threads", "num_workers",
     "belief_step_kernel", "belief_start_cache", "device", "collector", "ray_address", "ray_worker_cpus",
     "ray_worker_gpus", "ray_worker_memory"}
)

#: keys whose value is one of a fixed set
_CHOICES = {
    "encoder": ("auto", "vit"),
    "jlp_scale": ("seed", "jl"),
    "similarity": ("dot", "cosine"),
    "dtqn_gating": ("residual", "gru"),
    "belief_step_kernel": ("decode", "reference"),
    "lm_dtype": ("float32", "bfloat16", "int8"),
    "settings": ("helm", "tuned"),
    "collector": ("local", "ray"),
}
#: the extra loggers ``loggers=`` accepts (torchrl.record.loggers)
LOGGERS = ("tensorboard", "wandb", "csv")


def default_config(config_dir: str | pathlib.Path | None = None) -> dict:
    """The values of ``train.yaml``, before per-task defaults and overrides."""
    config_dir = pathlib.Path(config_dir) if config_dir is not None else DEFAULT_CONFIG_DIR
    return yaml.safe_load((config_dir / "train.yaml").read_text())


def _parse_value(key: str, text: str, default):
    """An override's value, parsed as YAML, with the slips people make named."""
    if text == "":
        return None
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as err:
        problem = getattr(err, "problem", None) or "invalid YAML"
        raise ValueError(
            f"{key}={text!r} is not valid YAML ({problem}); write a mapping as {key}=\"{{name: value}}\" "
            "(a space after each colon) and quote it for the shell"
        ) from None
    if isinstance(value, dict):
        slips = [k for k, v in value.items() if v is None and isinstance(k, str) and ":" in k]
        if slips:
            fixed = ", ".join(k.replace(":", ": ", 1) for k in slips)
            raise ValueError(
                f"{key}={text!r}: YAML needs a space after the colon in a mapping; write {key}=\"{{{fixed}}}\""
            )
    # numbers YAML reads as strings (1e6) or as floats (5.0e5) where an integer is wanted
    if isinstance(default, (int, float)) and not isinstance(default, bool) and isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float) and value.is_integer():
        value = int(value)
    return value


def load_config(
    overrides: Sequence[str] = (), config_dir: str | pathlib.Path | None = None, base: dict | None = None
) -> dict:
    """Builds a run's configuration.

    ``train.yaml`` < ``tasks.yaml`` entry of the env < (with ``settings=tuned``) the
    agent's entry of ``tuned.yaml``, the tuning sweep's choice < ``overrides``
    (``key=value`` strings, values parsed as YAML). An unknown key, a malformed override or a bad
    value raises ``ValueError`` naming it and what is accepted.

    Examples:
        >>> cfg = load_config(["agent=ppo", "env=Unlock", "seed=3", "total_frames=1e5"])
        >>> cfg["agent"], cfg["rollout_len"], cfg["lr"], cfg["total_frames"]
        ('ppo', 64, 0.0003, 100000)
        >>> load_config(["env_options={obs_mode:symbolic}"])
        Traceback (most recent call last):
        ...
        ValueError: env_options='{obs_mode:symbolic}': YAML needs a space after the colon ...
    """
    config_dir = pathlib.Path(config_dir) if config_dir is not None else DEFAULT_CONFIG_DIR
    cfg = dict(base) if base is not None else default_config(config_dir)
    tasks = yaml.safe_load((config_dir / "tasks.yaml").read_text()) or {}
    parsed: dict = {}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"argument {item!r} is not key=value (for example agent=ppo env=Unlock seed=1)")
        key, text = item.split("=", 1)
        key = key.strip().lstrip("+")
        if key not in cfg:
            raise ValueError(f"unknown config key {key!r}; known keys: {', '.join(sorted(cfg))}")
        parsed[key] = _parse_value(key, text, cfg[key])
    env_id = parsed.get("env", cfg["env"])
    short = resolve_env_id(str(env_id)).short_name
    for key, value in (tasks.get(short) or {}).items():
        if key not in cfg:
            raise ValueError(f"tasks.yaml sets unknown key {key!r} for {short}")
        cfg[key] = value
    settings = parsed.get("settings", cfg.get("settings", "helm"))
    if settings == "tuned":  # the tuning sweep's choice for the agent, over the per-task defaults
        agent = parsed.get("agent", cfg["agent"])
        tuned = (yaml.safe_load((config_dir / "tuned.yaml").read_text()) or {}) if (
            config_dir / "tuned.yaml").is_file() else {}
        entry = _tuned_entry(tuned, agent)
        for key, value in (entry.get("settings") or {}).items():
            if key not in cfg:
                raise ValueError(f"tuned.yaml sets unknown key {key!r} for {agent}")
            cfg[key] = value
    cfg.update(parsed)
    _validate(cfg)
    return cfg


def _tuned_entry(tuned: dict, agent: str) -> dict:
    """``agent``'s entry of ``tuned.yaml``, following ``same_as: <agent>`` (an agent that was
    not swept and takes another's choice, such as ELSLLM's ablations taking ELSLLM's)."""
    seen = [agent]
    while True:
        if agent not in tuned:
            via = f" (reached by same_as from {seen[0]!r})" if len(seen) > 1 else ""
            raise ValueError(
                f"settings=tuned: recipes/configs/tuned.yaml has no settings for agent {agent!r} yet{via} "
                f"(tuned: {', '.join(tuned) or 'none'}); run recipes/study.py sweep, or use settings=helm"
            )
        entry = tuned[agent] or {}
        target = entry.get("same_as")
        if target is None:
            return entry
        if target in seen:
            raise ValueError(f"tuned.yaml: same_as loops ({' -> '.join([*seen, target])})")
        if "settings" in entry:
            raise ValueError(f"tuned.yaml: the entry of {agent!r} has both same_as and settings; keep one")
        seen.append(target)
        agent = target


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _validate(cfg: dict) -> None:
    from elsllm_rl.agents import AGENTS

    if cfg["agent"] not in AGENTS:
        raise ValueError(f"unknown agent {cfg['agent']!r}; accepted: {', '.join(AGENTS)}")
    if not isinstance(cfg["env_options"], dict):
        raise ValueError(
            f"env_options must be a mapping, got {cfg['env_options']!r}; "
            'write it as env_options="{obs_mode: symbolic}"'
        )
    check_env_options(str(cfg["env"]), cfg["env_options"])
    positive = ["total_frames", "num_envs", "num_workers", "rollout_len", "epochs", "minibatches", "features", "window",
                "checkpoint_every", "final_window", "dtqn_target_update_frames"]
    for key in positive:
        if not isinstance(cfg[key], int) or isinstance(cfg[key], bool) or cfg[key] < 1:
            raise ValueError(f"{key} must be a positive integer, got {cfg[key]!r}")
    if not isinstance(cfg["lm_layer"], int) or isinstance(cfg["lm_layer"], bool) or (
        cfg["lm_layer"] != -1 and cfg["lm_layer"] < 1
    ):
        raise ValueError(f"lm_layer must be -1 (the last layer) or a layer number >= 1, got {cfg['lm_layer']!r}")
    if cfg["window"] < 2:
        raise ValueError(f"window must be at least 2 tokens, got {cfg['window']}")
    if cfg["num_envs"] % cfg["num_workers"]:
        raise ValueError(f"num_envs={cfg['num_envs']} must be a multiple of num_workers={cfg['num_workers']}")
    frames = cfg["num_envs"] * cfg["rollout_len"]
    if frames % cfg["minibatches"]:
        raise ValueError(f"num_envs*rollout_len={frames} must be a multiple of minibatches={cfg['minibatches']}")
    if cfg["agent"] == "lstm_ppo" and cfg["num_envs"] % cfg["minibatches"]:
        raise ValueError("lstm_ppo samples whole env sequences: num_envs must be a multiple of minibatches")
    for key in ("lr", "gamma", "gae_lambda", "clip_eps", "vf_coef", "max_grad_norm", "beta", "helm_beta", "ent_coef",
                "weight_decay", "dtqn_lr"):
        if not _is_number(cfg[key]) or cfg[key] < 0:
            raise ValueError(f"{key} must be a number >= 0, got {cfg[key]!r}")
    if cfg["ent_coef_final"] is not None and (not _is_number(cfg["ent_coef_final"]) or cfg["ent_coef_final"] < 0):
        raise ValueError(f"ent_coef_final must be null or a number >= 0, got {cfg['ent_coef_final']!r}")
    for key, accepted in _CHOICES.items():
        if cfg[key] not in accepted:
            raise ValueError(f"{key} must be one of {', '.join(accepted)}; got {cfg[key]!r}")
    for key in ("lr_anneal", "progress", "lstm_skip", "dtqn_double_q"):
        if not isinstance(cfg[key], bool):
            raise ValueError(f"{key} must be true or false, got {cfg[key]!r}")
    if not isinstance(cfg["belief_start_cache"], int) or cfg["belief_start_cache"] < 0:
        raise ValueError(f"belief_start_cache must be an integer >= 0, got {cfg['belief_start_cache']!r}")
    from elsllm_rl.device import resolve_device

    _validate_collector(cfg)
    # an unknown device, or a GPU this machine lacks
    if resolve_device(cfg["device"]).type != "cpu" and cfg["num_workers"] > 1 and cfg["collector"] == "local":
        raise ValueError(
            f"device={cfg['device']!r} runs with num_workers=1: one process holds the LM and the learner on the GPU"
        )
    if cfg["threads"] is not None and (not isinstance(cfg["threads"], int) or cfg["threads"] < 1):
        raise ValueError(f"threads must be null or a positive integer, got {cfg['threads']!r}")
    loggers = cfg["loggers"]
    if isinstance(loggers, str):
        loggers = cfg["loggers"] = [loggers]
    if not isinstance(loggers, list) or any(lg not in LOGGERS for lg in loggers):
        raise ValueError(
            f"loggers must be a list of {', '.join(LOGGERS)} (e.g. loggers=[tensorboard]), got {cfg['loggers']!r}"
        )
    if AGENTS[cfg["agent"]].uses_lm:
        from elsllm_rl.modules.lm.loading import resolve_lm

        try:
            resolve_lm(cfg["lm"])
        except (FileNotFoundError, ImportError) as err:
            raise ValueError(str(err)) from None


def _validate_collector(cfg: dict) -> None:
    if cfg["collector"] != "ray":
        return
    from elsllm_rl.training.collectors import ray_available

    if cfg["agent"] == "dtqn":
        raise ValueError("collector=ray: dtqn updates once per environment step from one process; use collector=local")
    if not ray_available():
        raise ValueError("collector=ray needs Ray: pip install 'elsllm_rl[ray]' (scripts/setup.sh installs it)")
    if not _is_number(cfg["ray_worker_cpus"]) or cfg["ray_worker_cpus"] <= 0:
        raise ValueError(f"ray_worker_cpus must be a number > 0, got {cfg['ray_worker_cpus']!r}")
    if not _is_number(cfg["ray_worker_gpus"]) or cfg["ray_worker_gpus"] < 0:
        raise ValueError(f"ray_worker_gpus must be a number >= 0 (a fraction of a GPU), got {cfg['ray_worker_gpus']!r}")
    memory = cfg["ray_worker_memory"]
    if memory is not None and (not isinstance(memory, int) or isinstance(memory, bool) or memory < 1):
        raise ValueError(f"ray_worker_memory must be null or a number of bytes, got {memory!r}")
    if cfg["ray_address"] is not None and not isinstance(cfg["ray_address"], str):
        raise ValueError(f"ray_address must be null or an address string, got {cfg['ray_address']!r}")


def config_fingerprint(cfg: dict) -> dict:
    """The part of a config a checkpoint must match to be resumed."""
    return {k: v for k, v in sorted(cfg.items()) if k not in RUN_ONLY_KEYS}
