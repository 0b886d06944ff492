"""Renders one observation of each env family to docs/img/ (PNG), for docs/envs.md.

Usage: .venv/bin/python scripts/render_env_observations.py
"""
from __future__ import annotations

import logging
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from elsllm_rl.envs import has_procgen, make_env
from elsllm_rl.envs.random_maze import RandomMazeEnv

OUT = pathlib.Path(__file__).resolve().parents[1] / "docs" / "img"


def _save(img: np.ndarray, name: str, title: str) -> None:
    fig, ax = plt.subplots(figsize=(3, 3), dpi=100)
    ax.imshow(img, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(OUT / name)
    plt.close(fig)
    logging.info("wrote %s", OUT / name)


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    OUT.mkdir(parents=True, exist_ok=True)
    maze = RandomMazeEnv()
    obs, _ = maze.reset(seed=3)
    _save(maze.render(), "random_maze_full.png", f"RandomMaze {maze.maze.shape[0]}x{maze.maze.shape[0]} (whole maze)")
    _save(obs, "random_maze_obs.png", "RandomMaze observation (9x9 crop)")
    td = make_env("DoorKey-5x5", seed=1).reset()
    _save(td["observation"].numpy(), "minigrid_rgb_obs.png", "DoorKey-5x5 RGB partial view (56x56)")
    td = make_env("DoorKey-5x5", seed=1, obs_mode="symbolic").reset()
    _save(
        td["observation"][..., 0].numpy().T, "minigrid_symbolic_obs.png", "DoorKey-5x5 symbolic grid (object channel)"
    )
    if has_procgen():
        for game in ("maze", "miner", "caveflyer", "dodgeball"):
            td = make_env(f"procgen:{game}", seed=0).reset()
            _save(
                td["observation"][0].permute(1, 2, 0).numpy(),
                f"procgen_{game}_obs.png",
                f"procgen:{game} (memory mode)",
            )


if __name__ == "__main__":
    main()
