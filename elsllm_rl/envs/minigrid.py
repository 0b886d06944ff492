"""MiniGrid tasks of the ELSLLM paper, with the 7x7 egocentric partial view."""
from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = [
    "MINIGRID_OBS_MODES",
    "MINIGRID_TASKS",
    "MiniGridSuccessInfo",
    "make_minigrid",
    "minigrid_observation_range",
]

#: short name -> gymnasium id, the seven tasks of the paper
MINIGRID_TASKS: dict[str, str] = {
    "DoorKey-5x5": "MiniGrid-DoorKey-5x5-v0",
    "DoorKey-6x6": "MiniGrid-DoorKey-6x6-v0",
    "Dynamic-Obstacles-Random-6x6": "MiniGrid-Dynamic-Obstacles-Random-6x6-v0",
    "FourRooms": "MiniGrid-FourRooms-v0",
    "KeyCorridorS3R1": "MiniGrid-KeyCorridorS3R1-v0",
    "RedBlueDoors-6x6": "MiniGrid-RedBlueDoors-6x6-v0",
    "Unlock": "MiniGrid-Unlock-v0",
}

#: ``"rgb"``: the 56x56x3 RGB partial view (HELM, the paper); ``"symbolic"``: the 7x7x3 grid
MINIGRID_OBS_MODES = ("rgb", "symbolic")


class MiniGridSuccessInfo(gym.Wrapper):
    """Sets ``info["success"]``: the episode terminated with a positive reward."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["success"] = bool(terminated and reward > 0)
        return obs, reward, terminated, truncated, info


def minigrid_observation_range(obs_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """True value range ``(low, high)`` of a MiniGrid observation, per channel.

    The symbolic grid holds (object index, colour index, state) per cell, whose ranges
    are 0..10, 0..5 and 0..2; the RGB view holds 0..255.
    """
    if obs_mode == "symbolic":
        from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX

        high = np.array(
            [max(OBJECT_TO_IDX.values()), max(COLOR_TO_IDX.values()), max(STATE_TO_IDX.values())],
            dtype=np.uint8,
        )
        return np.zeros(3, dtype=np.uint8), high
    return np.zeros(3, dtype=np.uint8), np.full(3, 255, dtype=np.uint8)


def make_minigrid(gym_id: str, obs_mode: str = "rgb", tile_size: int = 8, max_steps: int | None = None) -> gym.Env:
    """Builds one MiniGrid env with the partial view as a plain ``uint8`` image.

    Args:
        gym_id: the gymnasium id (``MiniGrid-...-v0``).
        obs_mode: ``"rgb"`` (``7*tile_size`` square RGB view) or ``"symbolic"`` (7x7x3).
        tile_size: pixels per cell of the RGB view (8 gives HELM's 56x56).
        max_steps: overrides the task's step limit.

    Examples:
        >>> env = make_minigrid("MiniGrid-DoorKey-5x5-v0", "symbolic")
        >>> env.reset(seed=0)[0].shape
        (7, 7, 3)
    """
    import minigrid  # noqa: F401  (registers the MiniGrid ids)
    from minigrid.wrappers import ImgObsWrapper, RGBImgPartialObsWrapper

    kwargs = {} if max_steps is None else {"max_steps": int(max_steps)}
    env = gym.make(gym_id, **kwargs)
    if obs_mode == "rgb":
        env = RGBImgPartialObsWrapper(env, tile_size=tile_size)
    env = ImgObsWrapper(env)
    return MiniGridSuccessInfo(env)
