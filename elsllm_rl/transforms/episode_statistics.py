"""Per-episode return, length and success, written at every step."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset

__all__ = ["EpisodeStatistics"]


class EpisodeStatistics(Transform):
    """Running episode return, length and success of each env.

    At every step, ``("next", "episode_return")`` holds the sum of rewards since the
    episode began, ``("next", "episode_length")`` the number of steps, and
    ``("next", "episode_success")`` whether the env's ``success`` flag has been set in
    this episode. Read them where ``("next", "done")`` is ``True`` to get one value per
    finished episode (:func:`elsllm_rl.evaluation.finished_episodes` does this). A reset
    zeros only the envs that are reset.

    Args:
        reward_key: the reward entry. Defaults to ``"reward"``.
        success_key: the per-step success flag written by the env. Defaults to ``"success"``.
        out_keys: ``[return_key, length_key, success_key]``. Defaults to
            ``["episode_return", "episode_length", "episode_success"]``.

    Examples:
        >>> from elsllm_rl.envs import make_env
        >>> env = make_env("RandomMaze", num_envs=2)
        >>> td = env.rollout(3, break_when_any_done=False)
        >>> td["next", "episode_length"][0, :, 0].tolist()[:1]
        [1]
    """

    def __init__(
        self,
        reward_key: NestedKey = "reward",
        success_key: NestedKey = "success",
        out_keys: list[NestedKey] | None = None,
    ):
        out_keys = ["episode_return", "episode_length", "episode_success"] if out_keys is None else list(out_keys)
        super().__init__(in_keys=[reward_key, success_key], out_keys=out_keys)
        self._return: torch.Tensor | None = None
        self._length: torch.Tensor | None = None
        self._success: torch.Tensor | None = None

    def _zeros(self, batch_shape: torch.Size) -> None:
        self._return = torch.zeros(*batch_shape, 1)
        self._length = torch.zeros(*batch_shape, 1, dtype=torch.int64)
        self._success = torch.zeros(*batch_shape, 1, dtype=torch.bool)

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        ret_key, len_key, succ_key = self.out_keys
        td.set(ret_key, self._return.clone())
        td.set(len_key, self._length.clone())
        td.set(succ_key, self._success.clone())
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict_reset.batch_size
        if tensordict is None or self._return is None or self._return.shape[:-1] != batch_shape:
            self._zeros(batch_shape)
        else:
            reset = _get_reset(self.parent.reset_keys[0], tensordict).reshape(*batch_shape, 1)
            self._return = torch.where(reset, 0.0, self._return)
            self._length = torch.where(reset, 0, self._length)
            self._success = self._success & ~reset
        return self._write(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward_key, success_key = self.in_keys
        reward = next_tensordict.get(reward_key).reshape(self._return.shape)
        self._return = self._return + reward
        self._length = self._length + 1
        success = next_tensordict.get(success_key, None)
        if success is not None:
            self._success = self._success | success.reshape(self._success.shape).bool()
        return self._write(next_tensordict)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("EpisodeStatistics keeps per-env state: use it as an env transform")

    forward = _call

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = (*self.parent.batch_size, 1)
        ret_key, len_key, succ_key = self.out_keys
        observation_spec[ret_key] = Unbounded(shape=shape, dtype=torch.float32)
        observation_spec[len_key] = Unbounded(shape=shape, dtype=torch.int64)
        observation_spec[succ_key] = Categorical(2, shape=shape, dtype=torch.bool)
        return observation_spec
