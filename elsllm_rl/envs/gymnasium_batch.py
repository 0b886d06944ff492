"""A TorchRL env that steps several gymnasium envs of one kind in one process."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["GymnasiumBatchEnv"]


class GymnasiumBatchEnv(EnvBase):
    """Several gymnasium envs with a discrete action space, as one batched TorchRL env.

    Each env is stepped in turn in this process, which costs far less per step than a
    :class:`~torchrl.envs.SerialEnv` of :class:`~torchrl.envs.GymWrapper` envs. Resets are
    per env: a reset with ``"_reset"`` resets only the flagged envs, and the other envs
    keep their current observation. The action is categorical (an integer per env).

    Outputs: ``"observation"`` (the env's ``uint8`` observation, with the spec bounds
    given by ``observation_low``/``observation_high``), ``"reward"``, ``"done"``,
    ``"terminated"``, ``"truncated"`` and ``"success"`` (``info["success"]`` of the step,
    ``False`` at reset).

    Args:
        env_fns: one callable per env, each returning a gymnasium env.
        batched: if ``False`` and a single env is given, the env is unbatched
            (``batch_size=()``); otherwise ``batch_size=(len(env_fns),)``.
        observation_low: lower bound of the observation values (scalar or array
            broadcastable to the observation shape). Defaults to the gymnasium box's.
        observation_high: upper bound, likewise. Symbolic MiniGrid grids pass their true
            value ranges here, so that scaling by the spec gives values in [0, 1].

    Examples:
        >>> from elsllm_rl.envs.random_maze import RandomMazeEnv
        >>> env = GymnasiumBatchEnv([RandomMazeEnv, RandomMazeEnv])
        >>> _ = env.set_seed(0)
        >>> td = env.rollout(5, break_when_any_done=False)
        >>> td["next", "observation"].shape
        torch.Size([2, 5, 9, 9, 3])
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        *,
        batched: bool = True,
        observation_low=None,
        observation_high=None,
    ):
        if len(env_fns) == 0:
            raise ValueError("GymnasiumBatchEnv needs at least one env")
        envs = [fn() for fn in env_fns]
        space = envs[0].observation_space
        if not isinstance(envs[0].action_space, gym.spaces.Discrete):
            raise TypeError(
                f"GymnasiumBatchEnv needs a Discrete action space, got {envs[0].action_space}"
            )
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(f"GymnasiumBatchEnv needs a Box observation space, got {space}")
        n = len(envs)
        batch_size = torch.Size([n]) if (batched or n > 1) else torch.Size([])
        super().__init__(device="cpu", batch_size=batch_size)
        self._envs = envs
        self._n = n
        self._obs_shape = tuple(space.shape)
        self._obs_dtype = space.dtype
        self._obs = np.zeros((n, *self._obs_shape), dtype=space.dtype)
        self._seeds: list[int | None] = [None] * n
        low = space.low if observation_low is None else np.broadcast_to(observation_low, space.shape)
        high = space.high if observation_high is None else np.broadcast_to(observation_high, space.shape)
        torch_dtype = torch.from_numpy(np.zeros((), dtype=space.dtype)).dtype
        self.observation_spec = Composite(
            observation=Bounded(
                low=torch.as_tensor(np.array(low), dtype=torch_dtype).expand(*batch_size, *self._obs_shape),
                high=torch.as_tensor(np.array(high), dtype=torch_dtype).expand(*batch_size, *self._obs_shape),
                shape=(*batch_size, *self._obs_shape),
                dtype=torch_dtype,
            ),
            success=Categorical(2, shape=(*batch_size, 1), dtype=torch.bool),
            shape=batch_size,
        )
        self.action_spec = Categorical(
            int(envs[0].action_space.n), shape=batch_size, dtype=torch.int64
        )
        self.reward_spec = Unbounded(shape=(*batch_size, 1), dtype=torch.float32)
        done = Categorical(2, shape=(*batch_size, 1), dtype=torch.bool)
        self.done_spec = Composite(
            done=done.clone(), terminated=done.clone(), truncated=done.clone(), shape=batch_size
        )

    @property
    def gym_envs(self) -> list[gym.Env]:
        """The wrapped gymnasium envs (read only)."""
        return list(self._envs)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            return
        # Each env's next reset is seeded with seed + i; later resets use its np_random.
        self._seeds = [int(seed) + i for i in range(self._n)]

    def _flags(self, values) -> torch.Tensor:
        return torch.as_tensor(np.asarray(values, dtype=bool)).view(*self.batch_size, 1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self._n).tolist()
        else:
            mask = [True] * self._n
        for i, do_reset in enumerate(mask):
            if do_reset:
                obs, _ = self._envs[i].reset(seed=self._seeds[i])
                self._seeds[i] = None
                self._obs[i] = obs
        false = self._flags([False] * self._n)
        return TensorDict(
            {
                "observation": torch.from_numpy(self._obs.copy()).view(*self.batch_size, *self._obs_shape),
                "success": false,
                "done": false.clone(),
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=self.batch_size,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").reshape(self._n).tolist()
        rewards = np.zeros(self._n, dtype=np.float32)
        terminated = np.zeros(self._n, dtype=bool)
        truncated = np.zeros(self._n, dtype=bool)
        success = np.zeros(self._n, dtype=bool)
        for i, (env, action) in enumerate(zip(self._envs, actions)):
            obs, reward, term, trunc, info = env.step(action)
            self._obs[i] = obs
            rewards[i] = reward
            terminated[i] = term
            truncated[i] = trunc
            success[i] = bool(info.get("success", False))
        shape = (*self.batch_size, 1)
        return TensorDict(
            {
                "observation": torch.from_numpy(self._obs.copy()).view(*self.batch_size, *self._obs_shape),
                "reward": torch.from_numpy(rewards).view(shape),
                "done": torch.from_numpy(terminated | truncated).view(shape),
                "terminated": torch.from_numpy(terminated).view(shape),
                "truncated": torch.from_numpy(truncated).view(shape),
                "success": torch.from_numpy(success).view(shape),
            },
            batch_size=self.batch_size,
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        for env in self._envs:
            env.close()
        super().close(raise_if_closed=raise_if_closed)
