"""TorchRL's own transform-test arrangements, on envs this project did not build.

torchrl's ``GymEnv`` of a gymnasium control task (float observations, unbounded in part)
and ``GymWrapper`` of a MiniGrid task with its image (``"pixels"``), each with
``ActionObservationToken`` and ``BeliefTransform``: a single env; a SerialEnv and a
ParallelEnv of transformed envs; the transforms over a SerialEnv and over a ParallelEnv.
"""
from __future__ import annotations

import functools

import gymnasium as gym
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import OneHot
from torchrl.envs import (
    Compose,
    GymEnv,
    GymWrapper,
    ParallelEnv,
    SerialEnv,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs

from elsllm_rl import ActionObservationToken, BeliefTransform
from tests.transforms.test_belief import (
    BETA,
    KEEP,
    WINDOW,
    _check_beliefs_match_recompute,
    _reference,
    _starts_from_done,
)

STEPS = 40  # CartPole episodes under these actions end within ~10-30 steps: partial resets happen


def cartpole():
    return GymEnv("CartPole-v1")


def minigrid_pixels():
    import minigrid  # noqa: F401  (registers the ids)
    from minigrid.wrappers import ImgObsWrapper

    return GymWrapper(ImgObsWrapper(gym.make("MiniGrid-DoorKey-5x5-v0", max_steps=12)))


BASES = {"cartpole": (cartpole, "observation"), "minigrid": (minigrid_pixels, "pixels")}


def transforms(obs_key: str) -> Compose:
    return Compose(
        ActionObservationToken(in_keys=["action", obs_key]),
        BeliefTransform(lm="tiny", beta=BETA, window=WINDOW, keep=KEEP),
    )


def transformed(base: str) -> TransformedEnv:
    make, key = BASES[base]
    return TransformedEnv(make(), transforms(key))


def arrangement(name: str, base: str):
    make, key = BASES[base]
    if name == "single":
        return transformed(base)
    if name == "serial_of_transformed":
        return SerialEnv(2, functools.partial(transformed, base))
    if name == "parallel_of_transformed":
        return ParallelEnv(2, functools.partial(transformed, base), mp_start_method="fork")
    if name == "transforms_over_serial":
        return TransformedEnv(SerialEnv(2, make), transforms(key))
    if name == "transforms_over_parallel":
        return TransformedEnv(ParallelEnv(2, make, mp_start_method="fork"), transforms(key))
    raise KeyError(name)


class FixedActions:
    """A policy playing a fixed action sequence per env (env i pushes one way for 5 + i
    steps, then the other): equal arrangements get equal actions, and CartPole falls
    within a few dozen steps, so episodes end at different steps in different envs."""

    def __init__(self, env):
        self.action_spec = env.full_action_spec[env.action_key]
        self.n = int(self.action_spec.space.n)
        self.t = 0

    def __call__(self, td):
        shape = td.batch_size
        env_index = torch.arange(max(1, shape.numel())).reshape(shape)
        index = (self.t // (5 + env_index)) % self.n
        self.t += 1
        if isinstance(self.action_spec, OneHot):
            td.set("action", torch.nn.functional.one_hot(index, self.n).to(self.action_spec.dtype))
        else:
            td.set("action", index)
        return td


def rollout(env, seed=0):
    env.set_seed(seed)
    return env.rollout(STEPS, FixedActions(env), break_when_any_done=False)


ARRANGEMENTS = ["single", "serial_of_transformed", "parallel_of_transformed",
                "transforms_over_serial", "transforms_over_parallel"]


@pytest.mark.parametrize("base", list(BASES))
@pytest.mark.parametrize("name", ARRANGEMENTS)
def test_specs_and_finite_tokens_and_beliefs(name, base):
    env = arrangement(name, base)
    try:
        check_env_specs(env)
        data = rollout(env)
    finally:
        env.close()
    assert torch.isfinite(data["next", "token"]).all()
    assert torch.isfinite(data["next", "belief"]).all()
    assert data["next", "belief"].abs().sum() > 0
    if base == "cartpole":
        assert data["next", "done"].any(), "the rollout should contain resets"


def _beliefs(name, base):
    env = arrangement(name, base)
    try:
        return rollout(env)
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("base", list(BASES))
def test_serial_and_parallel_give_equal_beliefs(base):
    results = {name: _beliefs(name, base) for name in ARRANGEMENTS[1:]}
    reference = results["serial_of_transformed"]
    for name, data in results.items():
        torch.testing.assert_close(data["next", "token"], reference["next", "token"], msg=name)
        torch.testing.assert_close(data["next", "belief"], reference["next", "belief"], atol=1e-5, rtol=0, msg=name)
        torch.testing.assert_close(data["belief"], reference["belief"], atol=1e-5, rtol=0, msg=name)


@pytest.mark.parametrize("name", ["transforms_over_serial", "serial_of_transformed"])
def test_collector_partial_resets_clear_only_the_reset_envs(name):
    env = arrangement(name, "cartpole")
    collector = Collector(env, FixedActions(env), frames_per_batch=60, total_frames=120)
    try:
        data = torch.cat([d for d in collector], -1)
    finally:
        collector.shutdown()
    done = data["next", "done"].squeeze(-1)
    # envs end episodes at different steps: a reset of one env happens while the other runs on
    assert (done[0] != done[1]).any()
    ref = _reference(data["token"].shape[-1])
    _check_beliefs_match_recompute(data["token"], data["belief"], _starts_from_done(data), ref)


def test_unbounded_values_pass_through_and_bounded_ones_are_scaled():
    env = TransformedEnv(cartpole(), ActionObservationToken())
    env.set_seed(0)
    td = env.reset()
    obs, token = td["observation"], td["token"]
    spec = env.observation_spec["observation"]
    low, high = spec.space.low, spec.space.high
    finite = torch.isfinite(low) & torch.isfinite(high)
    assert (~finite).any() and finite.any()
    torch.testing.assert_close(token[2:][~finite], obs[~finite])
    torch.testing.assert_close(token[2:][finite], ((obs - low) / (high - low))[finite])


def test_observation_norm_before_the_token_standardises():
    from torchrl.envs import ObservationNorm

    torch.manual_seed(0)
    env = TransformedEnv(cartpole(), ObservationNorm(in_keys=["observation"], standard_normal=True))
    env.set_seed(0)
    env.transform.init_stats(1000)
    env.append_transform(ActionObservationToken(obs_scaling="none"))
    data = env.rollout(1000, break_when_any_done=False)
    tokens = data["next", "token"][:, 2:]
    # the token holds the standardised observation as it is: roughly zero mean, unit spread
    torch.testing.assert_close(tokens, data["next", "observation"])
    assert tokens.mean(0).abs().max() < 0.5 and (tokens.std(0) - 1).abs().max() < 0.5


def test_non_finite_observation_raises_naming_the_key():
    token = ActionObservationToken(num_actions=2, obs_low=0.0, obs_high=1.0)
    env = TransformedEnv(cartpole(), token)
    env.reset()
    with pytest.raises(ValueError, match="'observation' holds non-finite"):
        token._make_token(torch.zeros(2), torch.tensor([0.0, float("nan"), 0.0, 0.0]))


def test_bounds_mode_refuses_unbounded_observations():
    env = TransformedEnv(cartpole(), ActionObservationToken(obs_scaling="bounds"))
    with pytest.raises(ValueError, match="no finite bounds"):
        env.reset()


def test_missing_key_error_names_the_keys_and_the_argument():
    env = TransformedEnv(minigrid_pixels(), ActionObservationToken())
    with pytest.raises(KeyError) as info:
        env.reset()
    message = str(info.value)
    assert "'observation'" in message and "'pixels'" in message
    assert "in_keys=['action', 'pixels']" in message
    env = TransformedEnv(cartpole(), BeliefTransform(lm="tiny", window=WINDOW))
    with pytest.raises(KeyError, match="append ActionObservationToken"):
        env.reset()
