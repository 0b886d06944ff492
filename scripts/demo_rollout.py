"""A short random-policy rollout on every env family, printing the episode figures.

Usage: .venv/bin/python scripts/demo_rollout.py [env_id ...]
"""
from __future__ import annotations

import sys

from elsllm_rl.envs import has_procgen, make_env


def main(env_ids: list[str]) -> None:
    for env_id in env_ids:
        env = make_env(env_id, num_envs=8, seed=0)
        td = env.rollout(200, break_when_any_done=False)
        done = td["next", "done"].squeeze(-1)
        ret = td["next", "episode_return"].squeeze(-1)[done]
        succ = td["next", "episode_success"].squeeze(-1)[done].float()
        print(
            f"{env_id:>24}: token {tuple(td['token'].shape[-1:])}, {int(done.sum())} episodes, "
            f"mean return {ret.mean().item():.3f}, success {succ.mean().item():.2f} (random policy)"
        )


if __name__ == "__main__":
    ids = sys.argv[1:] or ["RandomMaze", "DoorKey-5x5", "Unlock"] + (["procgen:maze"] if has_procgen() else [])
    main(ids)
