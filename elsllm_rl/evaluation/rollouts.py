"""Episodes of a trained agent: figures over N episodes, and a GIF of one episode."""
from __future__ import annotations

import pathlib

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from elsllm_rl.evaluation.trained_agent import TrainedAgent
from elsllm_rl.run.episodes import run_episodes

__all__ = ["agent_view", "env_frame", "envs_for_episodes", "record_episode", "run_episodes"]


def _exploration(greedy: bool) -> ExplorationType:
    return ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM


def envs_for_episodes(episodes: int, wanted: int) -> int:
    """The largest env count up to ``wanted`` that divides ``episodes``: the batch that
    :func:`run_episodes` can share them out over evenly.

    Examples:
        >>> envs_for_episodes(96, 16), envs_for_episodes(100, 8), envs_for_episodes(2, 16)
        (16, 5, 2)
    """
    return max(d for d in range(1, max(1, min(wanted, episodes)) + 1) if episodes % d == 0)


def _gym_env(env: EnvBase):
    base = env.base_env
    return base.gym_envs[0] if hasattr(base, "gym_envs") else None


def env_frame(env: EnvBase, observation: torch.Tensor) -> np.ndarray:
    """An RGB picture of the whole env now: MiniGrid's full grid (the agent's view
    highlighted), RandomMaze's whole maze; Procgen shows only its observation."""
    gym_env = _gym_env(env)
    unwrapped = getattr(gym_env, "unwrapped", None)
    if unwrapped is not None and hasattr(unwrapped, "get_frame"):  # MiniGrid
        return np.asarray(unwrapped.get_frame(highlight=True, tile_size=16))
    if unwrapped is not None and hasattr(unwrapped, "render"):
        frame = unwrapped.render()
        if frame is not None:
            return np.asarray(frame)
    return agent_view(observation)


def agent_view(observation: torch.Tensor) -> np.ndarray:
    """What the agent sees, as an RGB picture: the RGB views as they are, the symbolic
    MiniGrid grid drawn by MiniGrid's own renderer, Procgen's channels-first frame."""
    obs = observation.detach().cpu()
    if obs.ndim == 3 and obs.shape[0] == 3 and obs.shape[-1] != 3:  # channels first (Procgen)
        obs = obs.permute(1, 2, 0)
    arr = obs.numpy()
    if arr.shape[:2] == (7, 7) and arr.shape[-1] == 3 and arr.max() <= 10:  # symbolic MiniGrid grid
        from minigrid.core.grid import Grid

        grid, visible = Grid.decode(arr.astype(np.uint8))
        return np.asarray(grid.render(16, agent_pos=(3, 6), agent_dir=3, highlight_mask=visible))
    return arr.astype(np.uint8)


def _panel(frame: np.ndarray, view: np.ndarray, caption: str, height: int = 224):
    from PIL import Image, ImageDraw

    def scaled(a: np.ndarray):
        img = Image.fromarray(a)
        return img.resize((max(1, round(img.width * height / img.height)), height), Image.NEAREST)

    left, right = scaled(frame), scaled(view)
    gap, top = 8, 18
    canvas = Image.new("RGB", (left.width + gap + right.width, height + top), (255, 255, 255))
    canvas.paste(left, (0, top))
    canvas.paste(right, (left.width + gap, top))
    ImageDraw.Draw(canvas).text((4, 3), caption, fill=(0, 0, 0))
    return canvas


def record_episode(agent: TrainedAgent, path: str | pathlib.Path, greedy: bool = True, max_steps: int = 1000) -> dict:
    """Plays one episode on ``agent.env`` (a single env) and writes it as a GIF: the whole
    env on the left, what the agent sees on the right, step and return on top.

    Returns the episode's ``return``, ``length``, ``success`` and the GIF's ``path``.
    """
    env, policy = agent.env, agent.policy
    if env.batch_size.numel() > 1:
        raise ValueError("record_episode needs an env of one env (load_trained_agent(..., num_envs=1))")
    frames, total, step, success = [], 0.0, 0, False
    with torch.no_grad(), set_exploration_type(_exploration(greedy)):
        td: TensorDictBase = env.reset()
        frames.append(_panel(env_frame(env, td["observation"]), agent_view(td["observation"]), "step 0  return 0.00"))
        while step < max_steps:
            td = env.step(policy(td))
            step += 1
            total += float(td["next", "reward"].sum())
            nxt = td["next"]
            caption = f"step {step}  return {total:.2f}"
            frames.append(_panel(env_frame(env, nxt["observation"]), agent_view(nxt["observation"]), caption))
            if bool(nxt["done"].any()):
                success = bool(nxt.get("success", torch.zeros(1, dtype=torch.bool)).any())
                break
            td = step_mdp(td)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=200, loop=0)
    return {"return": total, "length": step, "success": success, "path": str(path)}
