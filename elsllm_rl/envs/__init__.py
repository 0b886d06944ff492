"""Environments of the ELSLLM paper: RandomMaze, MiniGrid and Procgen, as TorchRL envs."""
from __future__ import annotations

import gymnasium as gym

from elsllm_rl.envs.factory import RANDOM_MAZE_ID, EnvInfo, list_env_ids, make_env, resolve_env_id
from elsllm_rl.envs.gymnasium_batch import GymnasiumBatchEnv
from elsllm_rl.envs.minigrid import MINIGRID_TASKS, make_minigrid
from elsllm_rl.envs.procgen import PROCGEN_TASKS, has_procgen, make_procgen
from elsllm_rl.envs.random_maze import RandomMazeEnv, generate_maze

if RANDOM_MAZE_ID not in gym.registry:
    gym.register(RANDOM_MAZE_ID, entry_point="elsllm_rl.envs.random_maze:RandomMazeEnv")

__all__ = [
    "MINIGRID_TASKS",
    "PROCGEN_TASKS",
    "RANDOM_MAZE_ID",
    "EnvInfo",
    "GymnasiumBatchEnv",
    "RandomMazeEnv",
    "generate_maze",
    "has_procgen",
    "list_env_ids",
    "make_env",
    "make_minigrid",
    "make_procgen",
    "resolve_env_id",
]
