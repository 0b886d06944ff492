"""LSTM-PPO: the encoder followed by TorchRL's LSTMModule, trained over trajectory slices."""
from __future__ import annotations

from torchrl.envs import EnvBase, InitTracker, Transform
from torchrl.modules import LSTMModule

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic

__all__ = ["build", "env_transforms", "validate"]


def _lstm(cfg, input_size: int | None, role: str) -> LSTMModule:
    """The LSTM of ``role``: ``"shared"`` (the trunk's) keeps TorchRL's default state keys,
    ``"actor"`` and ``"critic"`` (``lstm_shared: false``) have their own."""
    if role == "shared":
        return LSTMModule(input_size=input_size, hidden_size=cfg.lstm_hidden, in_key="features", out_key="lstm_out")
    h, c = f"recurrent_state_h_{role}", f"recurrent_state_c_{role}"
    return LSTMModule(input_size=input_size, hidden_size=cfg.lstm_hidden, in_keys=["features", h, c],
                      out_keys=[f"lstm_out_{role}", ("next", h), ("next", c)])


def _roles(cfg) -> tuple[str, ...]:
    return ("shared",) if cfg.lstm_shared else ("actor", "critic")


def env_transforms(cfg) -> list[Transform]:
    """``is_init`` marks episode starts; the primers add the recurrent states to the specs."""
    # the primer reads the hidden size alone: any input width builds it
    return [InitTracker(), *(_lstm(cfg, 1, role).make_tensordict_primer() for role in _roles(cfg))]


def build(env: EnvBase, cfg) -> ActorCritic:
    return build_actor_critic(
        env, features=cfg.features, recurrent=lambda width, role: _lstm(cfg, width, role),
        recurrent_shared=bool(cfg.lstm_shared), recurrent_skip=bool(cfg.lstm_skip), encoder_kind=cfg.encoder,
        heads=cfg.heads,
    )


def validate(cfg: dict) -> None:
    """PPO's minibatches are whole env sequences: ``num_envs`` splits into ``minibatches``."""
    if cfg["num_envs"] % cfg["minibatches"]:
        raise ValueError("lstm_ppo samples whole env sequences: num_envs must be a multiple of minibatches")
