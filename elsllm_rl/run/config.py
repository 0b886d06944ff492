"""A run's configuration: the shipped YAML defaults, per-task and tuned settings, overrides.

Two ways in, one function: :func:`load_config` builds a new run's configuration from the
YAML files shipped with the package (``elsllm_rl/run/configs``, read with
``importlib.resources``, so an installed wheel trains from any directory) and, with
``resume=<run dir>``, reads the run's own ``config.json`` instead, so that nothing in
today's YAML files can change or block an old run.
"""
from __future__ import annotations

import contextlib
import copy
import functools
import importlib.resources
import pathlib
import stat
from collections.abc import Sequence

import yaml

from elsllm_rl.agents.dtqn import EPS_SCHEDULES
from elsllm_rl.envs.factory import check_env_options, resolve_env_id
from elsllm_rl.modules.dtqn import NETWORKS

__all__ = [
    "CONFIG_FILES",
    "RUN_ONLY_KEYS",
    "SETTINGS",
    "ConfigMismatchError",
    "check_overrides",
    "config_dir",
    "config_fingerprint",
    "default_config",
    "load_config",
    "normalise_legacy",
    "read_yaml",
    "resume_config",
    "tuned_settings",
]

class ConfigMismatchError(ValueError):
    """A resumed run was asked for another configuration than the one it was started with."""


#: the YAML files of a configuration directory
CONFIG_FILES = ("train.yaml", "tasks.yaml", "tuned.yaml", "sweep.yaml")

#: keys that may differ between a run and its resumption (they do not change the model
#: or the optimisation): a resumed run may extend its budget or change its workers.
RUN_ONLY_KEYS = frozenset(
    {"total_frames", "run_dir", "resume", "checkpoint_every", "loggers", "progress", "threads", "num_workers",
     "belief_start_cache", "device", "collector", "ray_address", "ray_worker_cpus",
     "ray_worker_gpus", "ray_worker_memory"}
)

#: what ``settings=`` accepts: ``per_task`` (HELM's published per-task settings, tasks.yaml)
#: or ``tuned`` (also the tuning sweep's choice for the agent and task family, tuned.yaml)
SETTINGS = ("per_task", "tuned")

#: the value a run whose config predates a key ran with, where today's default differs:
#: DTQN's epsilon fell linearly, and its network was this project's pre-norm one, before the
#: reference code's became the defaults (issue 45)
PREDATED = {"dtqn_eps_schedule": "linear", "dtqn_network": "prenorm"}

#: values older runs wrote under names since changed: ``(key, old) -> new``
LEGACY_VALUES = {("settings", "helm"): "per_task", ("jlp_scale", "seed"): "paper"}

#: keys whose value is one of a fixed set
_CHOICES = {
    "encoder": ("auto", "vit", "flat"),
    "jlp_scale": ("paper", "jl"),
    "similarity": ("dot", "cosine"),
    "dtqn_gating": ("residual", "gru"),
    "dtqn_eps_schedule": EPS_SCHEDULES,
    "dtqn_network": NETWORKS,
    "lm_dtype": ("float32", "bfloat16", "int8"),
    "settings": SETTINGS,
    "collector": ("local", "ray"),
    "advantage_norm": ("auto", "batch", "minibatch", "none"),
    "minibatch_cut": ("sequences", "spans"),
    "heads": ("helm", "sb3"),
}
#: the extra loggers ``loggers=`` accepts (torchrl.record.loggers)
LOGGERS = ("tensorboard", "wandb", "csv")


def config_dir() -> pathlib.Path:
    """The directory of the shipped YAML files (package data of ``elsllm_rl.run``)."""
    return pathlib.Path(str(importlib.resources.files("elsllm_rl.run") / "configs"))


def read_yaml(name: str, directory: str | pathlib.Path | None = None) -> dict:
    """One YAML file of a configuration directory (the shipped one by default); ``{}`` when absent.

    A fresh copy each call; the parse is cached while the file is unchanged (the dry run and
    the reports load thousands of configurations, and parsing the shipped files was most of
    their time).
    """
    path = pathlib.Path(directory if directory is not None else config_dir()) / name
    try:
        st = path.stat()
    except OSError:
        return {}
    if not stat.S_ISREG(st.st_mode):
        return {}
    return copy.deepcopy(_parsed_yaml(str(path.resolve()), st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=64)
def _parsed_yaml(path: str, mtime_ns: int, size: int) -> dict:
    return yaml.safe_load(pathlib.Path(path).read_text()) or {}


def default_config(directory: str | pathlib.Path | None = None) -> dict:
    """The values of ``train.yaml``, before per-task defaults and overrides.

    Examples:
        >>> cfg = default_config()
        >>> cfg["agent"], cfg["settings"]
        ('elsllm', 'per_task')
    """
    return read_yaml("train.yaml", directory)


def normalise_legacy(cfg: dict) -> dict:
    """``cfg`` with the values older runs wrote under old names renamed (``settings: helm``
    is ``per_task``, ``jlp_scale: seed`` is ``paper``); a new dict.

    Examples:
        >>> normalise_legacy({"settings": "helm", "jlp_scale": "seed", "lr": 1e-3})
        {'settings': 'per_task', 'jlp_scale': 'paper', 'lr': 0.001}
    """
    return {k: LEGACY_VALUES.get((k, v), v) if isinstance(v, str) else v for k, v in cfg.items()}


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
        with contextlib.suppress(ValueError):
            value = float(value)
    if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float) and value.is_integer():
        value = int(value)
    return value


def _parse_overrides(overrides: Sequence[str], known: dict) -> dict:
    parsed: dict = {}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"argument {item!r} is not key=value (for example agent=ppo env=Unlock seed=1)")
        key, text = item.split("=", 1)
        key = key.strip().lstrip("+")
        if key not in known:
            raise ValueError(f"unknown config key {key!r}; known keys: {', '.join(sorted(known))}")
        parsed[key] = _parse_value(key, text, known[key])
    return normalise_legacy(parsed)


def check_overrides(overrides: Sequence[str], config_dir: str | pathlib.Path | None = None) -> dict:
    """The ``key=value`` ``overrides`` parsed against the known keys, before anything runs: a
    word without ``=``, an unknown key or a value of the wrong kind raises ``ValueError``
    naming it (what :func:`load_config` would raise in each run, once).

    Examples:
        >>> check_overrides(["threads=1", "env_options={obs_mode: symbolic}"])
        {'threads': 1, 'env_options': {'obs_mode': 'symbolic'}}
        >>> check_overrides(["pretraining"])
        Traceback (most recent call last):
        ...
        ValueError: argument 'pretraining' is not key=value (for example agent=ppo env=Unlock seed=1)
    """
    return _parse_overrides(overrides, default_config(config_dir))


def load_config(overrides: Sequence[str] = (), config_dir: str | pathlib.Path | None = None) -> dict:
    """Builds a run's configuration.

    A new run: ``train.yaml`` < the task's budget (``tasks.yaml``) < its settings < ``overrides``
    (``key=value`` strings, values parsed as YAML). The settings are HELM's per-task ones
    (``settings=per_task``, ``tasks.yaml``) or, with ``settings=tuned``, the agent's
    ``tuned.yaml`` entry for the env's family, the tuning sweep's choice, in their place: a
    tuned agent takes no per-task value the sweep did not try. With ``resume=<run dir>``:
    the run's own ``config.json`` < ``overrides``, which may change only the run-only keys
    (:data:`RUN_ONLY_KEYS`: the budget, workers, logging, where it runs) or repeat a value
    the run already has. An unknown key, a malformed override or a bad value raises
    ``ValueError`` naming it and what is accepted.

    Args:
        overrides: ``key=value`` strings.
        config_dir: a directory with ``train.yaml``, ``tasks.yaml`` and ``tuned.yaml`` to
            read instead of the shipped ones.

    Examples:
        >>> cfg = load_config(["agent=ppo", "env=Unlock", "seed=3", "total_frames=1e5"])
        >>> cfg["agent"], cfg["rollout_len"], cfg["lr"], cfg["total_frames"]
        ('ppo', 64, 0.0003, 100000)
        >>> load_config(["env_options={obs_mode:symbolic}"])
        Traceback (most recent call last):
        ...
        ValueError: env_options='{obs_mode:symbolic}': YAML needs a space after the colon ...
    """
    defaults = default_config(config_dir)
    parsed = _parse_overrides(overrides, defaults)
    if parsed.get("resume"):
        return resume_config(parsed["resume"], parsed, defaults)
    cfg = dict(defaults)
    env_id = parsed.get("env", cfg["env"])
    short = resolve_env_id(str(env_id)).short_name
    tasks = read_yaml("tasks.yaml", config_dir)
    if parsed.get("settings", cfg["settings"]) == "tuned":  # the sweep's choice, and no per-task value
        agent = parsed.get("agent", cfg["agent"])
        chosen = ("tuned.yaml", agent, tuned_settings(agent, str(env_id), config_dir))
    else:
        chosen = ("tasks.yaml", short, (tasks.get("per_task") or {}).get(short) or {})
    for source, name, values in (("tasks.yaml", short, (tasks.get("budgets") or {}).get(short) or {}), chosen):
        for key, value in values.items():
            if key not in cfg:
                raise ValueError(f"{source} sets unknown key {key!r} for {name}")
            cfg[key] = value
    cfg.update(parsed)
    validate(cfg)
    return cfg


def resume_config(run_dir: str | pathlib.Path, parsed: dict, defaults: dict | None = None) -> dict:
    """The configuration of the run in ``run_dir`` (its ``config.json``), with ``parsed``
    overrides on its run-only keys; keys the run predates take their ``train.yaml``
    default.

    Raises:
        FileNotFoundError: ``run_dir`` holds no ``config.json``.
        ConfigMismatchError: an override changes a key that is not run-only (it would
            make another run; the message names each and the run's value).
    """
    import json

    path = pathlib.Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"resume={str(run_dir)!r}: no config.json there (not a run directory)")
    defaults = default_config() if defaults is None else defaults
    saved = normalise_legacy({**defaults, **json.loads(path.read_text())})
    changed = sorted(k for k, v in parsed.items() if k not in RUN_ONLY_KEYS and saved.get(k) != v)
    if changed:
        details = ", ".join(f"{k}: the run has {saved.get(k)!r}, asked {parsed[k]!r}" for k in changed)
        raise ConfigMismatchError(
            f"resume={str(run_dir)!r}: a resumed run keeps its config.json; only the run-only keys "
            f"({', '.join(sorted(RUN_ONLY_KEYS - {'resume', 'run_dir'}))}) may change ({details})"
        )
    cfg = {**saved, **parsed, "resume": str(run_dir)}
    validate(cfg)
    return cfg


def tuned_settings(agent: str, env: str, config_dir: str | pathlib.Path | None = None) -> dict:
    """The tuning sweep's settings for ``agent`` on ``env``'s task family (``minigrid``,
    ``random_maze``, ``procgen``), from ``tuned.yaml``.

    An entry ``same_as: <agent>`` takes another agent's entry (ELSLLM's ablations take
    ELSLLM's); a family entry ``same_as: <family>`` takes another family's choice (a family
    the sweep never ran on says so that way, in the file).

    Raises:
        ValueError: no entry for the agent or the family, or a ``same_as`` loop.

    Examples:
        >>> tuned_settings("elsllm_train_input", "Unlock")["lr"] == tuned_settings("elsllm", "Unlock")["lr"]
        True
    """
    tuned = read_yaml("tuned.yaml", config_dir)
    entry, agent_path = _follow(tuned, agent, "agent")
    family = resolve_env_id(env).family
    chosen, _ = _follow(entry, family, f"task family of {agent_path[-1]!r}")
    return dict(chosen.get("settings") or {})


def _follow(table: dict, name: str, what: str) -> tuple[dict, list[str]]:
    """``table[name]``, following ``same_as`` links; the entry and the names visited."""
    seen = [name]
    while True:
        if name not in table:
            via = f" (reached by same_as from {seen[0]!r})" if len(seen) > 1 else ""
            raise ValueError(
                f"settings=tuned: tuned.yaml has no settings for {what} {name!r} yet{via} "
                f"(there: {', '.join(table) or 'none'}); run recipes/study.py sweep, or use settings=per_task"
            )
        entry = table[name] or {}
        target = entry.get("same_as")
        if target is None:
            return entry, seen
        if target in seen:
            raise ValueError(f"tuned.yaml: same_as loops ({' -> '.join([*seen, target])})")
        if len(entry) > 1:
            raise ValueError(f"tuned.yaml: the entry of {name!r} has same_as and other keys; keep same_as alone")
        seen.append(target)
        name = target


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate(cfg: dict) -> None:
    """Checks every key's value, then the agent's own rules (``Agent.validate``).

    Raises:
        ValueError: the first bad value, named with what is accepted.
    """
    from elsllm_rl.agents import get_agent

    agent = get_agent(cfg["agent"])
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
    if agent.loop == "ppo" and frames % cfg["minibatches"]:  # PPO's minibatches split a batch; DTQN samples slices
        raise ValueError(f"num_envs*rollout_len={frames} must be a multiple of minibatches={cfg['minibatches']}")
    for key in ("lr", "gamma", "gae_lambda", "clip_eps", "vf_coef", "max_grad_norm", "beta", "helm_beta", "ent_coef",
                "weight_decay", "dtqn_lr"):
        if not _is_number(cfg[key]) or cfg[key] < 0:
            raise ValueError(f"{key} must be a number >= 0, got {cfg[key]!r}")
    if not _is_number(cfg["adam_eps"]) or cfg["adam_eps"] <= 0:
        raise ValueError(f"adam_eps must be a number > 0, got {cfg['adam_eps']!r}")
    if cfg["ent_coef_final"] is not None and (not _is_number(cfg["ent_coef_final"]) or cfg["ent_coef_final"] < 0):
        raise ValueError(f"ent_coef_final must be null or a number >= 0, got {cfg['ent_coef_final']!r}")
    for key, accepted in _CHOICES.items():
        if cfg[key] not in accepted:
            raise ValueError(f"{key} must be one of {', '.join(accepted)}; got {cfg[key]!r}")
    for key in ("lr_anneal", "progress", "lstm_skip", "lstm_shared", "dtqn_double_q", "gae_per_epoch"):
        if not isinstance(cfg[key], bool):
            raise ValueError(f"{key} must be true or false, got {cfg[key]!r}")
    if not isinstance(cfg["belief_start_cache"], int) or cfg["belief_start_cache"] < 0:
        raise ValueError(f"belief_start_cache must be an integer >= 0, got {cfg['belief_start_cache']!r}")
    _validate_collector(cfg)
    from elsllm_rl.device import resolve_device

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
    if agent.uses_lm:
        from elsllm_rl.modules.lm.loading import resolve_lm

        try:
            resolve_lm(cfg["lm"])
        except (FileNotFoundError, ImportError) as err:
            raise ValueError(str(err)) from None
    agent.validate(cfg)


def _validate_collector(cfg: dict) -> None:
    if cfg["collector"] != "ray":
        return
    import importlib.util

    if importlib.util.find_spec("ray") is None:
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
    return {k: v for k, v in sorted(normalise_legacy(cfg).items()) if k not in RUN_ONLY_KEYS}


def config_differences(saved: dict, now: dict) -> dict[str, tuple]:
    """``{key: (saved value, now value)}`` where two configs make different runs.

    Run-only keys are left out, and the keys the agent does not read
    (:meth:`~elsllm_rl.agents.Agent.reads`: PPO's keys for DTQN, an LM's for an agent
    without one); a key one of them predates counts at the value such runs had
    (:data:`PREDATED`) or else its ``train.yaml`` default, and a key
    ``train.yaml`` no longer has is ignored (it changes nothing today); values written under
    old names are read under the new ones.

    Examples:
        >>> config_differences({"lr": 1e-3, "total_frames": 5}, {"lr": 1e-3, "total_frames": 9})
        {}
        >>> config_differences({"lr": 1e-3}, {"lr": 2e-3})
        {'lr': (0.001, 0.002)}
    """
    from elsllm_rl.agents import AGENTS

    defaults = default_config()
    a, b = config_fingerprint(saved), config_fingerprint(now)
    agent = AGENTS.get(b.get("agent", a.get("agent")))
    out = {}
    for key in sorted((set(a) | set(b)) & set(defaults)):
        if agent is not None and not agent.reads(key) and a.get("agent") == b.get("agent"):
            continue
        va, vb = a.get(key, PREDATED.get(key, defaults[key])), b.get(key, PREDATED.get(key, defaults[key]))
        if va != vb:
            out[key] = (va, vb)
    return out
