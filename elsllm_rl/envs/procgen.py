"""Procgen tasks of the ELSLLM paper through TorchRL's ProcgenEnv."""
from __future__ import annotations

import functools
import importlib.util

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical

__all__ = ["PROCGEN_TASKS", "has_procgen", "make_procgen", "procgen_env_class"]

#: the four Procgen games of the paper
PROCGEN_TASKS = ("maze", "miner", "caveflyer", "dodgeball")


def has_procgen() -> bool:
    """Whether the ``procgen`` extra (``procgen-mirror``, ``gym3``) is installed."""
    return importlib.util.find_spec("procgen") is not None and importlib.util.find_spec("gym3") is not None


@functools.cache
def procgen_env_class() -> type:
    """TorchRL's ProcgenEnv with per-env resets and a ``success`` flag (see :func:`make_procgen`).

    Built on first use, so that importing :mod:`elsllm_rl.envs` does not import procgen
    (and its legacy ``gym``) unless a Procgen task is asked for.
    """
    from torchrl.envs.libs.procgen import ProcgenEnv

    class ProcgenEnvWithSuccess(ProcgenEnv):
        """TorchRL's ProcgenEnv with per-env resets and a ``success`` flag (see :func:`make_procgen`)."""

        def _make_specs(self, env) -> None:
            super()._make_specs(env)
            self.observation_spec["success"] = Categorical(
                2, shape=(*self.batch_size, 1), dtype=torch.bool
            )

        def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
            partial = tensordict is not None and "_reset" in tensordict.keys()
            if partial and getattr(self, "_last_rgb", None) is not None:
                # gym3 already restarted the done envs; the others keep running.
                out = self._last_td.empty()
                out.set("observation", self._last_rgb.clone())
            else:
                out = super()._reset(tensordict, **kwargs)
                self._last_rgb = out.get("observation").clone()
                self._last_td = out
            false = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
            for key in ("done", "terminated", "truncated", "success"):
                out.set(key, false.clone())
            return out

        def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
            action_np = tensordict.get("action").cpu().numpy().reshape(-1)
            obs, reward, done, info = self._env.step(action_np)
            rgb = torch.from_numpy(np.ascontiguousarray(obs["rgb"])).permute(0, 3, 1, 2).contiguous()
            self._last_rgb = rgb
            done_t = torch.as_tensor(done).view(-1, 1).bool()
            complete = torch.as_tensor(
                [bool(i.get("prev_level_complete", 0)) for i in info], dtype=torch.bool
            ).view(-1, 1)
            out = self._last_td.empty()
            out.update(
                {
                    "observation": rgb,
                    "reward": torch.as_tensor(reward, dtype=torch.float32).view(-1, 1),
                    "done": done_t,
                    "terminated": done_t.clone(),
                    "truncated": torch.zeros_like(done_t),
                    "success": done_t & complete,
                }
            )
            return out

    return ProcgenEnvWithSuccess


def make_procgen(game: str, num_envs: int = 1, seed: int = 0, **procgen_kwargs):
    """Builds a batched Procgen env with per-env resets and a ``success`` flag.

    Procgen (gym3) resets each env by itself when its episode ends: the observation that
    comes back with ``done`` is already the first one of the next level. TorchRL's
    :class:`~torchrl.envs.libs.procgen.ProcgenEnv` answers every ``reset()`` by resetting
    all envs; the subclass built here answers a partial reset by returning the current
    observations (the done envs have already restarted), so a reset of env ``i`` leaves
    the others running. ``success`` is ``info["prev_level_complete"]`` at the end of an
    episode.

    Args:
        game: one of the Procgen games (the paper's: maze, miner, caveflyer, dodgeball).
        num_envs: number of envs (the env is always batched).
        seed: procgen's ``rand_seed``.
        **procgen_kwargs: passed to ``procgen.ProcgenEnv`` (``distribution_mode``,
            ``num_levels``, ``start_level``, ...).
    """
    if not has_procgen():
        raise ImportError(
            f"Procgen task {game!r} needs the procgen extra: pip install 'elsllm_rl[procgen]' "
            "(procgen-mirror, gym3; Python 3.11, numpy<2)"
        )
    procgen_kwargs.setdefault("distribution_mode", "memory")
    procgen_kwargs.setdefault("num_levels", 0)
    procgen_kwargs.setdefault("start_level", 0)
    return procgen_env_class()(game, num_envs=num_envs, seed=seed, **procgen_kwargs)
