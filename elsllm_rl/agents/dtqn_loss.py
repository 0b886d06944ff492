"""DTQN's loss: Q-learning at every position of sampled trajectory slices, with a target network."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

__all__ = ["DTQNLoss"]


class DTQNLoss(LossModule):
    """Mean squared TD error over the real positions of ``[B, T]`` slices.

    At position ``t`` of a slice, ``Q(o_0..o_t)[a_t]`` is regressed on
    ``r_t + gamma (1 - terminated_t) max_a Q_target(o_1..o_{t+1})[a]``: the target network
    runs over the slice's next observations, causally, so position ``t`` of that pass sees
    the context that ends at ``o_{t+1}``. Padded positions (``("collector", "mask")``
    false) are left out. The target parameters are a frozen copy updated by
    :class:`~torchrl.objectives.HardUpdate`, as for TorchRL's ``DQNLoss``.

    Args:
        value_network: a module writing ``action_value`` ``(B, T, A)`` from the
            observations and the mask (:class:`~elsllm_rl.modules.dtqn.DTQNSequenceQ`).
        gamma: discount.
        double: Double Q-learning (van Hasselt et al. 2016): the online network picks the
            next action and the target network values it, which damps the max-operator
            overestimation of sparse-reward tasks; ``False``: ``max_a Q_target``.
    """

    @dataclass
    class _AcceptedKeys:
        action_value: NestedKey = "action_value"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        terminated: NestedKey = "terminated"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss", "q_mean", "td_abs"]

    value_network: TensorDictModuleBase
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(self, value_network: TensorDictModuleBase, gamma: float = 0.99, double: bool = False):
        super().__init__()
        self._set_deprecated_ctor_keys()
        self.convert_to_functional(value_network, "value_network", create_target_params=True)
        self.gamma = float(gamma)
        self.double = bool(double)

    def _set_deprecated_ctor_keys(self) -> None:  # no deprecated keys
        return None

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        mask = tensordict.get(keys.mask).bool()
        obs_key = self.value_network.in_keys[0]
        current = tensordict.select(obs_key, keys.mask).clone(False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            q = self.value_network(current).get(keys.action_value)
        action = tensordict.get(keys.action).long()
        q_taken = q.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        nxt = tensordict.get("next")
        following = TensorDict({obs_key: nxt.get(obs_key), keys.mask: mask}, batch_size=tensordict.batch_size)
        with (
            torch.no_grad(),
            self.target_value_network_params.to_module(self.value_network, preserve_module_state=False),
        ):
            q_next_all = self.value_network(following.clone(False)).get(keys.action_value)
        if self.double:
            with torch.no_grad(), self.value_network_params.to_module(self.value_network, preserve_module_state=False):
                pick = self.value_network(following.clone(False)).get(keys.action_value).argmax(-1, keepdim=True)
            q_next = q_next_all.gather(-1, pick).squeeze(-1)
        else:
            q_next = q_next_all.max(-1).values
        reward = nxt.get(keys.reward).reshape(q_taken.shape)
        terminated = nxt.get(keys.terminated).reshape(q_taken.shape).to(q_next.dtype)
        target = reward + self.gamma * (1.0 - terminated) * q_next
        error = (q_taken - target.detach())[mask]
        return TensorDict(
            {"loss": (error**2).mean(), "q_mean": q_taken[mask].detach().mean(), "td_abs": error.detach().abs().mean()},
            batch_size=[],
        )
