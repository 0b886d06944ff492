"""The collector a PPO run trains from: local (one process or ``MultiSyncCollector``) or Ray.

``collector=local`` (the default): ``num_workers=1`` steps the envs in the learner's process
(:class:`~torchrl.collectors.Collector`); more workers are subprocesses of a
:class:`~torchrl.collectors.MultiSyncCollector`. ``collector=ray``: ``num_workers`` remote
collectors of TorchRL's :class:`~torchrl.collectors.distributed.RayCollector`, on a local
Ray instance or a cluster (``ray_address``). Either way each worker builds its own env batch
and its own frozen LM once (the belief is computed where the env steps), the learner runs
the same PPO update, and after each update the policy weights go to the workers through
TorchRL's weight-sync schemes (shared memory locally, ``RayWeightSyncScheme`` on Ray).
With equal seeds both multi-worker collectors give the same batches.
"""
from __future__ import annotations

import functools
import importlib.util
import logging
import os

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import BaseCollector, Collector, MultiSyncCollector
from torchrl.envs import EnvBase

from elsllm_rl.agents import make_worker_env
from elsllm_rl.device import collector_devices
from elsllm_rl.training.threads import available_cores

__all__ = ["COLLECTORS", "make_collector", "ray_available", "worker_failure"]

logger = logging.getLogger(__name__)

COLLECTORS = ("local", "ray")


def ray_available() -> bool:
    """Whether Ray is installed (the ``ray`` extra: ``pip install 'elsllm_rl[ray]'``)."""
    return importlib.util.find_spec("ray") is not None


def worker_env_factories(cfg: dict, workers: int, envs_per_worker: int, env_seed: int, device: str = "cpu") -> list:
    """One picklable env constructor per worker: worker ``w`` builds ``envs_per_worker``
    envs seeded ``env_seed + 100 w`` (and seeds its own torch RNG with it, so its action
    sampling repeats), with its belief LM on ``device``."""
    worker_cfg = {**cfg, "device": device}
    return [functools.partial(make_worker_env, worker_cfg, envs_per_worker, env_seed + 100 * w) for w in range(workers)]


def _ray_init_config(cfg: dict) -> dict:
    address = cfg["ray_address"]
    config = {"address": address, "include_dashboard": False, "ignore_reinit_error": True,
              "log_to_driver": False}  # workers print their whole collector at start; errors come back as exceptions
    if address is None:
        # a local instance with the cores this process may run on (its CPU affinity, as
        # the torch thread rule uses); its workers at the driver's priority (Ray's default
        # niceness 15 starves them beside any other busy process)
        config["num_cpus"] = available_cores()
        os.environ.setdefault("RAY_worker_niceness", "0")
    return config


def make_collector(
    cfg: dict,
    env: EnvBase | None,
    policy: TensorDictModuleBase,
    actor: TensorDictModuleBase,
    total_frames: int,
    env_seed: int,
    device: torch.device,
) -> BaseCollector:
    """The run's collector, yielding ``num_envs * rollout_len`` frames a batch.

    Args:
        cfg: the run's config (``collector``, ``num_workers``, ``num_envs``,
            ``rollout_len`` and, for Ray, ``ray_address``, ``ray_worker_cpus``,
            ``ray_worker_gpus``, ``ray_worker_memory``).
        env: the learner's env batch, stepped in-process when ``num_workers=1`` locally
            (``None`` otherwise; it is then the caller's to close).
        policy: what the single in-process collector runs (the agent's ``policy``).
        actor: what the workers run (the agent's ``actor``; its weights are synced).
        total_frames: frames still to collect.
        env_seed: the seed of worker 0's envs (worker ``w``: ``env_seed + 100 w``).
        device: the learner's device.

    Returns:
        A :class:`~torchrl.collectors.Collector`, :class:`~torchrl.collectors.MultiSyncCollector`
        or :class:`~torchrl.collectors.distributed.RayCollector`. Multi-worker batches are
        stacked ``(workers, envs_per_worker, rollout_len)`` and stored on the CPU.

    Raises:
        ValueError: an unknown ``collector``, or Ray requested but not installed.
    """
    kind = cfg.get("collector", "local")
    if kind not in COLLECTORS:
        raise ValueError(f"collector must be one of {', '.join(COLLECTORS)}; got {kind!r}")
    workers = int(cfg["num_workers"])
    frames_per_batch = cfg["num_envs"] * cfg["rollout_len"]
    envs_per_worker = cfg["num_envs"] // workers
    total = total_frames or frames_per_batch
    if kind == "local" and workers == 1:
        if env is None:
            raise ValueError("the in-process collector needs the learner's env")
        return Collector(
            env, policy, frames_per_batch=frames_per_batch, total_frames=total,
            auto_register_policy_transforms=False,  # the agent's env transforms are explicit
            **collector_devices(device),
        )
    if kind == "local":
        from torchrl.weight_update import SharedMemWeightSyncScheme

        return MultiSyncCollector(
            worker_env_factories(cfg, workers, envs_per_worker, env_seed),
            actor,
            frames_per_batch=frames_per_batch,
            total_frames=total,
            cat_results="stack",
            auto_register_policy_transforms=False,
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
        )
    if not ray_available():
        raise ValueError("collector=ray needs Ray: pip install 'elsllm_rl[ray]' (scripts/setup.sh installs it)")
    from torchrl.collectors.distributed import RayCollector

    gpus = float(cfg["ray_worker_gpus"] or 0)
    worker_device = "cuda" if gpus > 0 else "cpu"
    remote = {"num_cpus": cfg["ray_worker_cpus"], "num_gpus": gpus or None}
    if cfg["ray_worker_memory"] is not None:
        remote["memory"] = int(cfg["ray_worker_memory"])
    collector = RayCollector(
        worker_env_factories(cfg, workers, envs_per_worker, env_seed, device=worker_device),
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=total,
        num_collectors=workers,
        sync=True,  # one batch from every worker per iteration, stacked as the local collector does
        collector_class=Collector,
        collector_kwargs={"auto_register_policy_transforms": False},
        env_device="cpu",
        policy_device=worker_device,
        storing_device="cpu",  # what crosses the network: CPU tensors
        ray_init_config=_ray_init_config(cfg),
        remote_configs=remote,
    )
    collector.update_policy_weights_()  # the learner's initial weights to every worker (and the Gloo group up)
    return collector


def worker_failure(err: BaseException) -> str | None:
    """A one-line description when ``err`` is a Ray worker's death or error, else ``None``."""
    if not ray_available():
        return None
    import ray.exceptions

    if isinstance(err, ray.exceptions.RayActorError):
        return f"a Ray collector worker died: {str(err).splitlines()[0] if str(err) else type(err).__name__}"
    if isinstance(err, ray.exceptions.RayTaskError):
        cause = err.cause if getattr(err, "cause", None) is not None else err
        last = str(cause).splitlines()[-1] if str(cause) else ""
        return f"a Ray collector worker failed: {type(cause).__name__}: {last}"
    if isinstance(err, ray.exceptions.RayError):
        return f"Ray failed: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
    return None
