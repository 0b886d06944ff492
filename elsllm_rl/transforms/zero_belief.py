"""A belief of zeros: the memory-free control with ELSLLM's network shape."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["ZeroBelief"]


class ZeroBelief(Transform):
    """Writes a belief of zeros (``width`` wide) at reset and at every step.

    ELSLLM's actor-critic reads ``concat(CNN(o_t), belief)``; with this transform in place of
    :class:`~elsllm_rl.transforms.BeliefTransform` it has the same shape and width, and no
    memory: the belief carries nothing, so the weights that read it get no gradient. No LM
    runs.

    Args:
        width: the belief's width (the LM's hidden size, 384 for MiniLM).
        out_keys: ``[belief_key]``, default ``["belief"]``.

    Examples:
        >>> from elsllm_rl import make_env
        >>> env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
        >>> env.append_transform(ZeroBelief(width=8))
        TransformedEnv(...)
        >>> td = env.rollout(3)
        >>> td["next", "belief"].shape, float(td["next", "belief"].abs().sum())
        (torch.Size([2, 3, 8]), 0.0)
    """

    def __init__(self, width: int, out_keys: list[NestedKey] | None = None):
        if not isinstance(width, int) or width < 1:
            raise ValueError(f"ZeroBelief width must be a positive integer, got {width!r}")
        super().__init__(in_keys=[], out_keys=["belief"] if out_keys is None else list(out_keys))
        self.width = width

    def _zeros(self, tensordict: TensorDictBase) -> torch.Tensor:
        return torch.zeros(*tensordict.batch_size, self.width, device=tensordict.device)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.set(self.out_keys[0], self._zeros(tensordict_reset))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._zeros(next_tensordict))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._zeros(next_tensordict))
        return next_tensordict

    forward = _call

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*self.parent.batch_size, self.width), dtype=torch.float32, device=observation_spec.device
        )
        return observation_spec
