"""Episodes for belief probes: the tokens an agent saw and the latent state behind each."""
from __future__ import annotations

import logging
import pathlib
from dataclasses import dataclass

import numpy as np
import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from elsllm_rl.probes.latents import LatentReader, Target, latent_reader

__all__ = ["ProbeData", "collect_probe_data"]

logger = logging.getLogger(__name__)


@dataclass
class ProbeData:
    """Recorded steps of ``N`` envs over ``T`` steps, in time order per env.

    Attributes:
        tokens: ``(N, T, d_a + d_o)``: ``concat(onehot(a_{t-1}), o_t)`` as ELSLLM's token
            transform writes it (the action part is zero at an episode start).
        is_init: ``(N, T)``: the step starts an episode.
        episode: ``(N, T)``: an id per episode, unique over the data (probe splits keep
            each episode on one side).
        latents: name -> ``(N, T)`` float tensor of each target's true value.
        targets: the targets' descriptions (kind, classes).
        num_actions: ``d_a``, the one-hot part of the token.
        behaviour: the policy that acted (``"random"`` or a run directory).
    """

    tokens: torch.Tensor
    is_init: torch.Tensor
    episode: torch.Tensor
    latents: dict[str, torch.Tensor]
    targets: tuple[Target, ...]
    num_actions: int
    behaviour: str = "random"

    @property
    def observation_tokens(self) -> torch.Tensor:
        """``o_t`` alone (HELM's token): the token without its action part."""
        return self.tokens[..., self.num_actions :]

    @property
    def num_episodes(self) -> int:
        return int(self.episode.max()) + 1


def collect_probe_data(
    env_id: str | EnvBase,
    *,
    num_envs: int = 64,
    steps: int = 320,
    seed: int = 0,
    env_options: dict | None = None,
    policy: str | pathlib.Path | None = None,
) -> ProbeData:
    """Runs a behaviour policy on ``num_envs`` envs for ``steps`` steps and records, for
    every step, the token and the latent state (:mod:`~elsllm_rl.probes.latents`).

    Args:
        env_id: a MiniGrid task or RandomMaze (any id ``make_env`` accepts but Procgen),
            or a built TorchRL env: a batch of ``num_envs`` in-process gymnasium envs
            (:class:`~elsllm_rl.envs.gymnasium_batch.GymnasiumBatchEnv`) with the
            ``token`` transform, whose envs state their latents
            (:class:`~elsllm_rl.probes.latents.EnvLatents`) or are MiniGrid or
            RandomMaze envs. It is closed at the end.
        num_envs: envs stepped together (episodes run to their end or to the last step).
        steps: steps per env.
        seed: seed of the envs and of the random policy.
        env_options: ``make_env`` options (e.g. ``{"obs_mode": "symbolic"}``).
        policy: ``None`` (default): uniformly random actions; or a run directory of
            ``recipes/train.py``, whose trained policy acts (sampling its actions) on the
            env it was trained on (``env_id`` and ``env_options`` must then match it).

    Raises:
        ValueError: an env without a latent reader, or a run trained on another env.

    Examples:
        >>> data = collect_probe_data("DoorKey-5x5", num_envs=2, steps=10, env_options={"obs_mode": "symbolic"})
        >>> data.tokens.shape, data.latents["direction"].shape
        (torch.Size([2, 10, 154]), torch.Size([2, 10]))
        >>> [t.name for t in data.targets][:3]
        ['pos_x', 'pos_y', 'direction']
    """
    from elsllm_rl.envs import make_env

    torch.manual_seed(seed)
    if isinstance(env_id, EnvBase):
        if policy is not None:
            raise ValueError("a built env runs with the random policy; pass an env id to use a trained run")
        env, actor = env_id, None
        env.set_seed(seed)
    elif policy is None:
        env = make_env(env_id, num_envs=num_envs, seed=seed, **(env_options or {}))
        actor = None
    else:
        from elsllm_rl.evaluation.trained_agent import load_trained_agent

        trained = load_trained_agent(policy, num_envs=num_envs, seed=seed)
        if trained.config["env"] != env_id or trained.config["env_options"] != (env_options or {}):
            raise ValueError(
                f"the run in {str(policy)!r} trained on env={trained.config['env']} "
                f"env_options={trained.config['env_options']}, not env={env_id} env_options={env_options or {}}"
            )
        env, actor = trained.env, trained.policy
    gym_envs = getattr(env.base_env, "gym_envs", None)
    if gym_envs is None:
        raise ValueError(f"{env_id}: probes read the latent state of in-process gymnasium envs (not parallel=True)")
    root = env.reset()
    if root.batch_size != torch.Size([num_envs]):
        root = root.reshape(num_envs)
    readers: list[LatentReader] = [latent_reader(e) for e in gym_envs]
    targets = readers[0].targets
    num_actions = int(env.full_action_spec[env.action_key].space.n)

    tokens, starts, rows = [], [], []
    is_init = torch.ones(num_envs, dtype=torch.bool)
    for t in range(steps):
        for i, (reader, gym_env) in enumerate(zip(readers, gym_envs, strict=True)):
            if is_init[i]:
                reader.start(gym_env)
        rows.append([reader.read(gym_env) for reader, gym_env in zip(readers, gym_envs, strict=True)])
        tokens.append(root.get("token").reshape(num_envs, -1).clone())
        starts.append(is_init.clone())
        if actor is None:
            root = env.rand_action(root)
        else:
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                root = actor(root)
        step, root = env.step_and_maybe_reset(root)
        is_init = step.get(("next", "done")).reshape(num_envs).clone()
        if (t + 1) % 100 == 0:
            logger.info("probe episodes: %d / %d steps", t + 1, steps)
    env.close()

    is_init_t = torch.stack(starts, 1)
    episode = (torch.cumsum(is_init_t.reshape(-1).long(), 0) - 1).reshape(num_envs, steps)
    latents = {
        tgt.name: torch.tensor(np.array([[row[i][tgt.name] for row in rows] for i in range(num_envs)]),
                               dtype=torch.float32)
        for tgt in targets
    }
    return ProbeData(
        tokens=torch.stack(tokens, 1), is_init=is_init_t, episode=episode, latents=latents, targets=targets,
        num_actions=num_actions, behaviour="random" if policy is None else str(policy),
    )
