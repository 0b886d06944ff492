"""LSTM-PPO: the encoder followed by TorchRL's LSTMModule, trained over trajectory slices."""
from __future__ import annotations

from torchrl.envs import EnvBase, InitTracker, Transform
from torchrl.modules import LSTMModule

from elsllm_rl.agents.actor_critic import ActorCritic, build_actor_critic

__all__ = ["build", "env_transforms", "validate"]


def _lstm(cfg) -> LSTMModule:
    return LSTMModule(input_size=cfg.features, hidden_size=cfg.lstm_hidden, in_key="features", out_key="lstm_out")


def env_transforms(cfg) -> list[Transform]:
    """``is_init`` marks episode starts; the primer adds the recurrent state to the specs."""
    return [InitTracker(), _lstm(cfg).make_tensordict_primer()]


def build(env: EnvBase, cfg) -> ActorCritic:
    return build_actor_critic(
        env, features=cfg.features, recurrent=_lstm(cfg), recurrent_out_key="lstm_out",
        recurrent_skip=bool(cfg.lstm_skip), encoder_kind=cfg.encoder,
    )


def validate(cfg: dict) -> None:
    """PPO's minibatches are whole env sequences: ``num_envs`` splits into ``minibatches``."""
    if cfg["num_envs"] % cfg["minibatches"]:
        raise ValueError("lstm_ppo samples whole env sequences: num_envs must be a multiple of minibatches")
