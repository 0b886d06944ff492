"""Per-episode figures from collected data, and the paper's final-window summary."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["EpisodeLog", "finished_episodes", "run_episodes"]


def finished_episodes(data: TensorDictBase) -> dict[str, torch.Tensor]:
    """Return, length and success of each episode that ends in ``data``.

    Reads ``("next", "episode_return" | "episode_length" | "episode_success")`` where
    ``("next", "done")`` is set (see :class:`~elsllm_rl.transforms.EpisodeStatistics`).
    """
    done = data.get(("next", "done")).reshape(-1)
    out = {}
    for key in ("episode_return", "episode_length", "episode_success"):
        out[key] = data.get(("next", key)).reshape(-1)[done].to(torch.float32)
    return out


@dataclass
class EpisodeLog:
    """Finished episodes with the frame count at which each ended.

    :meth:`final` gives the paper's "final" figures: the mean over the episodes that
    ended within the last ``window`` environment frames.
    """

    frames: list[int] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[float] = field(default_factory=list)
    successes: list[float] = field(default_factory=list)

    def add(self, frame: int, episodes: dict[str, torch.Tensor]) -> None:
        n = episodes["episode_return"].numel()
        self.frames += [frame] * n
        self.returns += episodes["episode_return"].tolist()
        self.lengths += episodes["episode_length"].tolist()
        self.successes += episodes["episode_success"].tolist()

    def final(self, total_frames: int, window: int) -> dict[str, float]:
        keep = [i for i, f in enumerate(self.frames) if f > total_frames - window]
        if not keep:
            nan = float("nan")
            return {"final_return": nan, "final_episode_length": nan, "final_success_rate": nan, "final_episodes": 0}
        mean = lambda xs: float(sum(xs[i] for i in keep) / len(keep))
        return {
            "final_return": mean(self.returns),
            "final_episode_length": mean(self.lengths),
            "final_success_rate": mean(self.successes),
            "final_episodes": len(keep),
        }

    def state_dict(self) -> dict:
        return {"frames": self.frames, "returns": self.returns, "lengths": self.lengths, "successes": self.successes}

    def load_state_dict(self, state: dict) -> None:
        self.frames, self.returns = list(state["frames"]), list(state["returns"])
        self.lengths, self.successes = list(state["lengths"]), list(state["successes"])


def run_episodes(env: EnvBase, policy, episodes: int, greedy: bool = True) -> dict[str, torch.Tensor]:
    """Return, length and success of ``episodes`` complete episodes of ``policy`` on ``env``.

    Every env of the batch plays the same number of episodes (``episodes`` must be a
    multiple of the batch size), so short episodes are not over-counted by stopping at
    the first ``episodes`` to finish. The env needs the
    :class:`~elsllm_rl.transforms.EpisodeStatistics` entries (``make_env`` adds them).

    Args:
        env: the agent's env (``TrainedAgent.env``).
        policy: the acting policy.
        episodes: how many episodes in all.
        greedy: the most likely action (``True``) or a sampled one.

    Examples:
        >>> from elsllm_rl.envs import make_env
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env = make_env("DoorKey-5x5", num_envs=2, obs_mode="symbolic")
        >>> out = run_episodes(env, RandomPolicy(env.action_spec), episodes=2, greedy=False)
        >>> out["episode_return"].shape
        torch.Size([2])
    """
    n = max(1, env.batch_size.numel())
    if episodes < 1 or episodes % n:
        raise ValueError(f"episodes={episodes} must be a positive multiple of the env batch size {n}")
    quota = episodes // n
    counts = torch.zeros(n, dtype=torch.long)
    found: dict[str, list[torch.Tensor]] = {"episode_return": [], "episode_length": [], "episode_success": []}
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM):
        td = env.reset()
        while bool((counts < quota).any()):
            td = policy(td)
            td, td_root = env.step_and_maybe_reset(td)
            done = td.get(("next", "done")).reshape(n)
            take = done & (counts < quota)
            if bool(take.any()):
                for key, values in found.items():
                    values.append(td.get(("next", key)).reshape(n)[take].to(torch.float32))
                counts += take.long()
            td = td_root
    return {key: torch.cat(values) for key, values in found.items()}
