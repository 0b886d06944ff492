"""The ELSLLM token: concat(onehot(a_{t-1}), flat(o_t))."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite, OneHot, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset

__all__ = ["OBS_SCALINGS", "ActionObservationToken", "MissingKeyError"]

#: the observation scalings ``ActionObservationToken(obs_scaling=...)`` accepts
OBS_SCALINGS = ("auto", "bounds", "none")


class MissingKeyError(KeyError):
    """A transform's in_key is not among its parent env's keys (the message says which are)."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0])


def missing_key_error(transform: str, role: str, key: NestedKey, available, argument: str) -> MissingKeyError:
    """The error of a transform whose ``key`` is missing from its parent's spec.

    ``argument`` is the argument to pass, with ``<key>`` standing for the key to read;
    when the parent has exactly one key, it is filled in.
    """
    available = list(available)
    keys = ", ".join(repr(k) for k in available)
    argument = argument.replace("<key>", repr(available[0]) if len(available) == 1 else f"<{role} key>")
    return MissingKeyError(
        f"{transform} reads the {role} from {key!r}, but the parent env has no such key (it has: {keys}); "
        f"pass {argument}"
    )


class ActionObservationToken(Transform):
    """Writes the ELSLLM token ``x_t = concat(onehot(a_{t-1}), flat(o_t))``.

    At reset the action part is all zeros (``a_init``, not a one-hot); at every step it is
    the one-hot of the action just taken. The observation is flattened and scaled to
    ``[0, 1]`` by the bounds of its spec, ``(o - low) / (high - low)``: images by 255, the
    symbolic MiniGrid grid by its true value ranges (the env declares them in its spec).

    The transform keeps the last one-hot action per env, so a reset of some envs (the
    ``"_reset"`` mask that batched envs and collectors send) zeros only those envs' action
    part; the other envs keep their token. It works on batched and unbatched parents, in
    :class:`~torchrl.envs.SerialEnv` and :class:`~torchrl.envs.ParallelEnv` workers and in
    collector workers alike.

    Args:
        in_keys: ``[action_key, observation_key]``. Defaults to
            ``["action", "observation"]``.
        out_keys: ``[token_key]``. Defaults to ``["token"]``.
        num_actions: size of the one-hot; defaults to the parent's categorical or one-hot
            action spec.
        obs_low: lower bound used for scaling; defaults to the observation spec's.
        obs_high: upper bound used for scaling; defaults to the observation spec's.
        obs_scaling: ``"auto"`` (default: scale the values with finite bounds, pass the
            others through), ``"bounds"`` (every value must have finite bounds, else
            ``ValueError``) or ``"none"`` (the raw observation).
        include_action: ``False`` leaves the action part out (``x_t = flat(o_t)``), the
            observation-only tokens of HELM.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from elsllm_rl.envs import make_env
        >>> env = make_env("DoorKey-5x5", obs_mode="symbolic", token=False)
        >>> env = TransformedEnv(env, ActionObservationToken())
        >>> td = env.reset()
        >>> td["token"].shape  # 7 actions + 7*7*3 observation values
        torch.Size([154])
        >>> bool(td["token"][:7].eq(0).all())
        True

        Any TorchRL env with a discrete action works, with its own keys:

        >>> from torchrl.envs import GymEnv
        >>> env = TransformedEnv(GymEnv("CartPole-v1"), ActionObservationToken())
        >>> env.reset()["token"].shape  # 2 actions + 4 unbounded floats, passed through
        torch.Size([6])
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        *,
        num_actions: int | None = None,
        obs_low: torch.Tensor | float | None = None,
        obs_high: torch.Tensor | float | None = None,
        include_action: bool = True,
        obs_scaling: str = "auto",
    ):
        in_keys = ["action", "observation"] if in_keys is None else list(in_keys)
        out_keys = ["token"] if out_keys is None else list(out_keys)
        if len(in_keys) != 2 or len(out_keys) != 1:
            raise ValueError(
                "ActionObservationToken takes in_keys=[action_key, observation_key] and "
                f"out_keys=[token_key], got in_keys={in_keys}, out_keys={out_keys}"
            )
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if num_actions is not None and num_actions < 1:
            raise ValueError(f"num_actions must be >= 1, got {num_actions}")
        if obs_scaling not in OBS_SCALINGS:
            raise ValueError(f"obs_scaling must be one of {OBS_SCALINGS}, got {obs_scaling!r}")
        self._num_actions = num_actions
        self.include_action = include_action
        self.obs_scaling = obs_scaling
        self._obs_low = obs_low
        self._obs_high = obs_high
        self._offset: torch.Tensor | None = None
        self._scale: torch.Tensor | None = None
        self._last_action: torch.Tensor | None = None

    # ----------------------------------------------------------------- keys
    @property
    def action_key(self) -> NestedKey:
        return self.in_keys[0]

    @property
    def observation_key(self) -> NestedKey:
        return self.in_keys[1]

    @property
    def token_key(self) -> NestedKey:
        return self.out_keys[0]

    # ----------------------------------------------------------------- sizes
    @property
    def num_actions(self) -> int:
        if self._num_actions is None:
            parent = self.parent
            if parent is None:
                raise RuntimeError(
                    "ActionObservationToken: num_actions is unknown; pass it or attach the "
                    "transform to an env"
                )
            action_spec = parent.full_action_spec
            if self.action_key not in action_spec.keys(True, True):
                raise missing_key_error(
                    "ActionObservationToken", "action", self.action_key, action_spec.keys(True, True),
                    f"in_keys=[<key>, {self.observation_key!r}]",
                )
            spec = action_spec[self.action_key]
            if isinstance(spec, (Categorical, OneHot)):
                self._num_actions = int(spec.space.n)
            else:
                raise TypeError(
                    f"ActionObservationToken needs a discrete action spec, got {type(spec).__name__}"
                )
        return self._num_actions

    def _observation_spec_of_parent(self) -> TensorSpec:
        parent = self.parent
        if parent is None:
            raise RuntimeError("ActionObservationToken must be attached to an env")
        return self._observation_spec(parent.full_observation_spec)

    def _observation_spec(self, observation_spec: Composite) -> TensorSpec:
        if self.observation_key not in observation_spec.keys(True, True):
            raise missing_key_error(
                "ActionObservationToken", "observation", self.observation_key, observation_spec.keys(True, True),
                f"in_keys=[{self.action_key!r}, <key>]",
            )
        return observation_spec[self.observation_key]

    def _obs_event_shape(self, obs_spec: TensorSpec) -> torch.Size:
        batch_dims = len(self.parent.batch_size)
        return obs_spec.shape[batch_dims:]

    def _scaling(self, obs_spec: TensorSpec | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(offset, scale) with ``scaled = (obs - offset) * scale``, flattened per env.

        Values without finite bounds get offset 0 and scale 1 (``"auto"``), and so do all
        values with ``"none"``.
        """
        if self._scale is None:
            obs_spec = self._observation_spec_of_parent() if obs_spec is None else obs_spec
            event = self._obs_event_shape(obs_spec)
            size = int(event.numel())
            if self.obs_scaling == "none":
                self._offset, self._scale = torch.zeros(size), torch.ones(size)
                return self._offset, self._scale

            def bound(given, name, fill):
                if given is not None:
                    return torch.as_tensor(given, dtype=torch.float32).expand(event)
                value = getattr(getattr(obs_spec, "space", None), name, None)
                if value is None:  # an Unbounded spec
                    return torch.full(event, fill)
                value = value.to(torch.float32)
                # spec bounds carry the batch dims: take env 0's
                while value.ndim > len(event):
                    value = value[0]
                return value.expand(event)

            low = bound(self._obs_low, "low", -float("inf")).reshape(-1)
            high = bound(self._obs_high, "high", float("inf")).reshape(-1)
            finite = torch.isfinite(low) & torch.isfinite(high)
            if self.obs_scaling == "bounds" and not bool(finite.all()):
                raise ValueError(
                    f"ActionObservationToken(obs_scaling='bounds'): {int((~finite).sum())} of the {size} values of "
                    f"{self.observation_key!r} have no finite bounds; pass obs_low and obs_high, or use "
                    "obs_scaling='auto' (pass them through) or 'none'"
                )
            span = high - low
            if bool((finite & (span <= 0)).any()):
                raise ValueError(
                    f"ActionObservationToken: the bounds of {self.observation_key!r} must have high > low everywhere"
                )
            self._offset = torch.where(finite, low, torch.zeros_like(low))
            self._scale = torch.where(finite, 1.0 / span, torch.ones_like(span))
        return self._offset, self._scale

    @property
    def token_dim(self) -> int:
        """``d_a + d_o``: the one-hot size (0 without the action) plus the observation size."""
        return self._token_size(self._observation_spec_of_parent())

    def _token_size(self, obs_spec: TensorSpec) -> int:
        return self.num_actions * self.include_action + int(self._obs_event_shape(obs_spec).numel())

    # ----------------------------------------------------------------- compute
    def _make_token(self, last_action: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        offset, scale = self._scaling()
        batch_shape = last_action.shape[:-1]
        flat = obs.reshape(*batch_shape, -1).to(torch.float32)
        flat = (flat - offset) * scale
        if not bool(torch.isfinite(flat).all()):
            raise ValueError(
                f"ActionObservationToken: the observation {self.observation_key!r} holds non-finite values "
                "(NaN or inf); the token would poison the belief"
            )
        if not self.include_action:
            return flat
        return torch.cat([last_action, flat], dim=-1)

    def _onehot(self, action: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        n = self.num_actions
        if action.shape == (*batch_shape, n):  # already one-hot
            return action.to(torch.float32)
        return torch.nn.functional.one_hot(action.reshape(batch_shape).long(), n).to(torch.float32)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch_shape = next_tensordict.batch_size
        self._last_action = self._onehot(tensordict.get(self.action_key), batch_shape)
        token = self._make_token(self._last_action, next_tensordict.get(self.observation_key))
        next_tensordict.set(self.token_key, token)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict_reset.batch_size
        zeros = torch.zeros(*batch_shape, self.num_actions)
        if tensordict is None or self._last_action is None or self._last_action.shape != zeros.shape:
            self._last_action = zeros
        else:
            reset = _get_reset(self.parent.reset_keys[0], tensordict).reshape(*batch_shape, 1)
            self._last_action = torch.where(reset, zeros, self._last_action)
        token = self._make_token(self._last_action, tensordict_reset.get(self.observation_key))
        tensordict_reset.set(self.token_key, token)
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "ActionObservationToken needs the previous action: use it as an env transform"
        )

    forward = _call

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        parent = self.parent
        obs_spec = self._observation_spec(observation_spec)
        self._scaling(obs_spec)
        d = self._token_size(obs_spec)
        observation_spec[self.token_key] = Unbounded(
            shape=(*parent.batch_size, d), dtype=torch.float32, device=obs_spec.device
        )
        return observation_spec
