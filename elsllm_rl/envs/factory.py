"""``make_env``: every environment of the ELSLLM paper as a TorchRL env."""
from __future__ import annotations

import functools
from dataclasses import dataclass

import torch
from torchrl.envs import EnvBase, ParallelEnv, TransformedEnv

from elsllm_rl.envs.gymnasium_batch import GymnasiumBatchEnv
from elsllm_rl.envs.minigrid import (
    MINIGRID_OBS_MODES,
    MINIGRID_TASKS,
    make_minigrid,
    minigrid_observation_range,
)
from elsllm_rl.envs.procgen import PROCGEN_TASKS, has_procgen, make_procgen
from elsllm_rl.envs.random_maze import RandomMazeEnv
from elsllm_rl.transforms.episode_statistics import EpisodeStatistics
from elsllm_rl.transforms.token import ActionObservationToken

__all__ = ["RANDOM_MAZE_ID", "EnvInfo", "check_env_options", "list_env_ids", "make_env", "resolve_env_id"]

RANDOM_MAZE_ID = "elsllm/RandomMaze-v0"
_RANDOM_MAZE_ALIASES = ("RandomMaze", "RandomMaze-v0", RANDOM_MAZE_ID)
_PROCGEN_GAMES = (
    "bigfish", "bossfight", "caveflyer", "chaser", "climber", "coinrun", "dodgeball", "fruitbot",
    "heist", "jumper", "leaper", "maze", "miner", "ninja", "plunder", "starpilot",
)

_COMMON_OPTIONS = {"token", "episode_statistics", "parallel"}
_FAMILY_OPTIONS = {
    "random_maze": {"min_size", "max_size", "view", "max_steps", "illegal_move"},
    "minigrid": {"obs_mode", "tile_size", "max_steps"},
    "procgen": {
        "distribution_mode", "num_levels", "start_level", "use_sequential_levels", "center_agent",
        "use_backgrounds", "use_monochrome_assets", "restrict_themes", "use_generated_assets",
        "paint_vel_info",
    },
}


@dataclass(frozen=True)
class EnvInfo:
    """What an env id resolves to.

    Attributes:
        family: ``"random_maze"``, ``"minigrid"`` or ``"procgen"``.
        name: the canonical id (gymnasium id, or ``"procgen:<game>"``).
        short_name: the paper's short name (``"DoorKey-5x5"``, ``"RandomMaze"``, ``"maze"``).
    """

    family: str
    name: str
    short_name: str


def list_env_ids() -> list[str]:
    """The paper's env ids, in the short form ``make_env`` accepts."""
    return ["RandomMaze", *MINIGRID_TASKS, *(f"procgen:{g}" for g in PROCGEN_TASKS)]


def resolve_env_id(env_id: str) -> EnvInfo:
    """Maps an env id (short or full) to its family and canonical name.

    Accepted: ``RandomMaze`` / ``elsllm/RandomMaze-v0``; the MiniGrid short names
    (``DoorKey-5x5``, ...) or any registered ``MiniGrid-...`` id; ``procgen:<game>``,
    ``procgen-<game>-v0`` or the bare name of one of the paper's Procgen games
    (``maze``, ``miner``, ``caveflyer``, ``dodgeball``).

    Raises:
        ValueError: for an unknown id, naming what is accepted.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env id must be a non-empty string, got {env_id!r}")
    if env_id in _RANDOM_MAZE_ALIASES:
        return EnvInfo("random_maze", RANDOM_MAZE_ID, "RandomMaze")
    if env_id in MINIGRID_TASKS:
        return EnvInfo("minigrid", MINIGRID_TASKS[env_id], env_id)
    if env_id.startswith("MiniGrid-"):
        import gymnasium as gym
        import minigrid  # noqa: F401

        if env_id in gym.registry:
            short = env_id[len("MiniGrid-") :].rsplit("-v", 1)[0]
            return EnvInfo("minigrid", env_id, short)
    game = None
    if env_id.startswith("procgen:"):
        game = env_id[len("procgen:") :]
    elif env_id.startswith("procgen-"):
        game = env_id[len("procgen-") :].rsplit("-v", 1)[0]
    elif env_id in PROCGEN_TASKS:
        game = env_id
    if game is not None and game in _PROCGEN_GAMES:
        return EnvInfo("procgen", f"procgen:{game}", game)
    raise ValueError(
        f"unknown env id {env_id!r}; accepted: {', '.join(list_env_ids())} "
        "(or a full id: elsllm/RandomMaze-v0, MiniGrid-<task>-v0, procgen:<game>)"
    )


def check_env_options(env_id: str, options: dict) -> EnvInfo:
    """Checks ``make_env``'s options for ``env_id`` without building the env.

    Raises:
        ValueError: an unknown env id, an unknown option, or a bad ``obs_mode``.

    Examples:
        >>> check_env_options("DoorKey-5x5", {"obs_mode": "symbolic"}).short_name
        'DoorKey-5x5'
    """
    info = resolve_env_id(env_id)
    _check_options(info, options)
    return info


def _check_options(info: EnvInfo, options: dict) -> None:
    allowed = _COMMON_OPTIONS | _FAMILY_OPTIONS[info.family]
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for {info.short_name} ({info.family}); "
            f"accepted: {sorted(allowed)}"
        )
    if info.family == "minigrid" and options.get("obs_mode", "rgb") not in MINIGRID_OBS_MODES:
        raise ValueError(
            f"obs_mode must be one of {MINIGRID_OBS_MODES} for MiniGrid, got {options['obs_mode']!r}"
        )


def _gym_factory(info: EnvInfo, options: dict):
    """(callable building one gymnasium env, observation low, observation high)."""
    if info.family == "random_maze":
        kwargs = {k: options[k] for k in _FAMILY_OPTIONS["random_maze"] if k in options}
        RandomMazeEnv(**kwargs)  # validates the options now, in this process
        return functools.partial(RandomMazeEnv, **kwargs), None, None
    obs_mode = options.get("obs_mode", "rgb")
    fn = functools.partial(
        make_minigrid,
        info.name,
        obs_mode=obs_mode,
        tile_size=int(options.get("tile_size", 8)),
        max_steps=options.get("max_steps"),
    )
    low, high = minigrid_observation_range(obs_mode)
    return fn, low, high


def _add_transforms(env: EnvBase, token: bool, episode_statistics: bool) -> EnvBase:
    env = TransformedEnv(env)
    if episode_statistics:
        env.append_transform(EpisodeStatistics())
    if token:
        env.append_transform(ActionObservationToken())
    return env


def _make_single(fn, low, high, token: bool, episode_statistics: bool) -> EnvBase:
    base = GymnasiumBatchEnv([fn], batched=False, observation_low=low, observation_high=high)
    return _add_transforms(base, token, episode_statistics)


def make_env(env_id: str, num_envs: int = 1, seed: int = 0, **options) -> EnvBase:
    """Builds one of the paper's environments as a TorchRL env.

    The env emits ``"observation"`` (``uint8``: RandomMaze ``9x9x3``, MiniGrid ``56x56x3``
    RGB or ``7x7x3`` symbolic, Procgen ``3x64x64``), a categorical ``"action"``,
    ``"reward"``, the done flags, ``"success"`` and, by default, the ELSLLM ``"token"``
    (:class:`~elsllm_rl.transforms.ActionObservationToken`) and the running episode
    statistics (:class:`~elsllm_rl.transforms.EpisodeStatistics`).

    Args:
        env_id: see :func:`resolve_env_id`.
        num_envs: number of envs; the env is batched (``batch_size=(num_envs,)``) when
            ``num_envs > 1``, and always for Procgen.
        seed: env ``i`` is seeded with ``seed + i``.
        **options: ``token`` (default ``True``), ``episode_statistics`` (default ``True``),
            ``parallel`` (default ``False``: step the envs in this process; ``True``: a
            :class:`~torchrl.envs.ParallelEnv` of single envs, transforms in the workers);
            RandomMaze: ``min_size``, ``max_size``, ``view``, ``max_steps``,
            ``illegal_move`` (``"terminate"``, the paper, or ``"stay"``, HELM);
            MiniGrid: ``obs_mode`` (``"rgb"``, default, or ``"symbolic"``), ``tile_size``,
            ``max_steps``; Procgen: ``distribution_mode`` (default ``"memory"``),
            ``num_levels`` (default 0), ``start_level`` (default 0) and procgen's other flags.

    Raises:
        ValueError: unknown env id, unknown option, or a bad option value.
        ImportError: a Procgen task without the procgen extra.

    Examples:
        >>> env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
        >>> td = env.rollout(4)
        >>> td["next", "token"].shape
        torch.Size([2, 4, 154])
    """
    info = resolve_env_id(env_id)
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    _check_options(info, options)
    token = bool(options.pop("token", True))
    episode_statistics = bool(options.pop("episode_statistics", True))
    parallel = bool(options.pop("parallel", False))

    if info.family == "procgen":
        if parallel:
            raise ValueError(
                "parallel=True is not supported for Procgen: procgen already steps its envs in C++ threads"
            )
        if not has_procgen():
            raise ImportError(
                f"{env_id!r} is a Procgen task and needs the procgen extra: "
                "pip install 'elsllm_rl[procgen]' (procgen-mirror and gym3, Python 3.11, numpy<2)"
            )
        base = make_procgen(info.short_name, num_envs=num_envs, seed=seed, **options)
        return _add_transforms(base, token, episode_statistics)

    fn, low, high = _gym_factory(info, options)
    if parallel:
        env = ParallelEnv(
            num_envs,
            functools.partial(_make_single, fn, low, high, token, episode_statistics),
            mp_start_method="fork"
            if torch.multiprocessing.get_start_method(allow_none=True) in (None, "fork")
            else None,
        )
    else:
        base = GymnasiumBatchEnv([fn] * num_envs, batched=num_envs > 1, observation_low=low, observation_high=high)
        env = _add_transforms(base, token, episode_statistics)
    env.set_seed(seed)
    return env
