"""The hidden state of the world, read from the simulator: what a belief probe decodes.

Each reader follows one gymnasium env through its episodes and, at every step, returns
the true latent variables behind the observation ``o_t``. They are chosen so that the
agent's current view does not always show them:

MiniGrid (read from ``env.unwrapped``):

- ``pos_x``, ``pos_y`` (continuous): the agent's absolute cell. The 7x7 egocentric view
  never shows it directly.
- ``direction`` (4 classes): the agent's absolute heading (0 east, 1 south, 2 west, 3
  north). The view is egocentric, so only the surroundings hint at it.
- ``carrying_key`` (2 classes): the agent holds the key (tasks with a key). The view shows
  a carried object only in the cell under the agent.
- ``door_open`` / ``door_locked`` (2 classes): the door's state (locked only for a door
  locked at the start: DoorKey, Unlock). Tasks with several doors name them by colour,
  ``door_red_open``, ``door_blue_open`` (RedBlueDoors); a single door is ``door`` whatever
  its colour (Unlock draws it per episode).
- ``key_seen``, ``door_seen`` (2 classes): the object has been in the view at some step of
  this episode so far.
- ``key_since_seen``, ``door_since_seen`` (continuous): steps since the object was last in
  view, capped at ``SINCE_CAP`` (the cap also stands for "not yet seen").

RandomMaze (read from :class:`~elsllm_rl.envs.random_maze.RandomMazeEnv`):

- ``pos_row``, ``pos_col`` (continuous): the agent's absolute cell (the 9x9 crop is
  centred on the agent and mazes are 5..25 cells wide).
- ``goal_dx``, ``goal_dy`` (continuous): the goal's offset from the agent in cells.
- ``goal_direction`` (8 classes): the compass sector of that offset (0 east, counter
  clockwise in steps of 45 degrees, rows growing downwards).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SINCE_CAP", "EnvLatents", "LatentReader", "MiniGridLatents", "RandomMazeLatents", "Target",
           "latent_reader"]

#: the cap of the ``*_since_seen`` targets (and their value before the first sighting)
SINCE_CAP = 64

_KEY, _DOOR = 5, 4  # minigrid OBJECT_TO_IDX


@dataclass(frozen=True)
class Target:
    """A latent variable: its name, ``"continuous"`` (ridge, R²) or ``"discrete"`` (logistic,
    accuracy), and the number of classes of a discrete one."""

    name: str
    kind: str
    classes: int = 0


class LatentReader:
    """Reads one env's latent variables step by step (base class).

    ``start(env)`` is called on the first observation of an episode and ``read(env)`` on
    every observation (the first one included, after ``start``); both take the gymnasium
    env the observation came from.
    """

    targets: tuple[Target, ...] = ()

    def start(self, env) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def read(self, env) -> dict[str, float]:  # pragma: no cover - overridden
        raise NotImplementedError


class MiniGridLatents(LatentReader):
    """MiniGrid's latents (module docstring). The doors are those of the layout the env
    holds when the reader is built (after a reset): every task of the suite keeps their
    number across episodes, and the colours too where there are several."""

    def __init__(self, env):
        grid = env.unwrapped
        objects = [o for o in grid.grid.grid if o is not None and o.type in ("door", "key")]
        self.has_key = any(o.type == "key" for o in objects) or (
            grid.carrying is not None and grid.carrying.type == "key"
        )
        doors = [o for o in objects if o.type == "door"]
        # label -> colour to match (None: the only door, any colour)
        self.doors = {"door": None} if len(doors) == 1 else {f"door_{o.color}": o.color for o in doors}
        self.locked = {label for label, color in self.doors.items()
                       if any(o.is_locked for o in doors if color is None or o.color == color)}
        targets = [Target("pos_x", "continuous"), Target("pos_y", "continuous"), Target("direction", "discrete", 4)]
        if self.has_key:
            targets += [Target("carrying_key", "discrete", 2), Target("key_seen", "discrete", 2),
                        Target("key_since_seen", "continuous")]
        for label in sorted(self.doors):
            targets.append(Target(f"{label}_open", "discrete", 2))
            if label in self.locked:
                targets.append(Target(f"{label}_locked", "discrete", 2))
            targets += [Target(f"{label}_seen", "discrete", 2), Target(f"{label}_since_seen", "continuous")]
        self.targets = tuple(targets)
        self._since: dict[str, int] = {}

    def start(self, env) -> None:
        self._since = {}

    def _visible(self, env) -> set[str]:
        from minigrid.core.constants import IDX_TO_COLOR

        image = env.unwrapped.gen_obs()["image"]
        seen = set()
        if (image[..., 0] == _KEY).any():
            seen.add("key")
        colors = {IDX_TO_COLOR[int(c)] for c in np.unique(image[..., 1][image[..., 0] == _DOOR])}
        for label, color in self.doors.items():
            if colors and (color is None or color in colors):
                seen.add(label)
        return seen

    def read(self, env) -> dict[str, float]:
        grid = env.unwrapped
        visible = self._visible(env)
        for name in list(self._since):
            self._since[name] += 1
        for name in visible:
            self._since[name] = 0
        out = {"pos_x": float(grid.agent_pos[0]), "pos_y": float(grid.agent_pos[1]), "direction": float(grid.agent_dir)}
        doors = [o for o in grid.grid.grid if o is not None and o.type == "door"]
        if self.has_key:
            out["carrying_key"] = float(grid.carrying is not None and grid.carrying.type == "key")
            self._seen_targets(out, "key")
        for label, color in self.doors.items():
            door = next((o for o in doors if color is None or o.color == color), None)
            out[f"{label}_open"] = float(door is not None and door.is_open)
            if label in self.locked:
                out[f"{label}_locked"] = float(door is not None and door.is_locked)
            self._seen_targets(out, label)
        return out

    def _seen_targets(self, out: dict, name: str) -> None:
        since = self._since.get(name)
        out[f"{name}_seen"] = float(since is not None)
        out[f"{name}_since_seen"] = float(SINCE_CAP if since is None else min(since, SINCE_CAP))


class RandomMazeLatents(LatentReader):
    """RandomMaze's latents (module docstring)."""

    targets = (
        Target("pos_row", "continuous"), Target("pos_col", "continuous"),
        Target("goal_dx", "continuous"), Target("goal_dy", "continuous"),
        Target("goal_direction", "discrete", 8),
    )

    def start(self, env) -> None:
        pass

    def read(self, env) -> dict[str, float]:
        maze = env.unwrapped
        row, col = (int(v) for v in maze.agent)
        d_row, d_col = (int(g) - int(a) for g, a in zip(maze.goal, maze.agent, strict=True))
        angle = math.atan2(-d_row, d_col)  # rows grow downwards: up is +y
        sector = round(angle / (math.pi / 4)) % 8
        return {
            "pos_row": float(row), "pos_col": float(col), "goal_dx": float(d_col), "goal_dy": float(d_row),
            "goal_direction": float(sector),
        }


class EnvLatents(LatentReader):
    """The latents an env states itself: any gymnasium env whose unwrapped env has a
    ``latent_targets`` attribute (a tuple of :class:`Target`) and a ``latents()`` method
    returning ``{name: value}`` for the current step. This is how a user's own env
    exposes its hidden state to ``recipes/probe.py``."""

    def __init__(self, env):
        self.targets = tuple(env.unwrapped.latent_targets)

    def start(self, env) -> None:
        pass

    def read(self, env) -> dict[str, float]:
        return {k: float(v) for k, v in env.unwrapped.latents().items()}


def latent_reader(env) -> LatentReader:
    """The reader for a gymnasium env: one that states its latents (:class:`EnvLatents`),
    MiniGrid or RandomMaze.

    Raises:
        ValueError: an env whose latent state this module does not read (Procgen).

    Examples:
        >>> from elsllm_rl.envs.random_maze import RandomMazeEnv
        >>> env = RandomMazeEnv()
        >>> _ = env.reset(seed=0)
        >>> reader = latent_reader(env)
        >>> reader.start(env)
        >>> sorted(reader.read(env))
        ['goal_direction', 'goal_dx', 'goal_dy', 'pos_col', 'pos_row']
    """
    from elsllm_rl.envs.random_maze import RandomMazeEnv

    base = env.unwrapped
    if hasattr(base, "latent_targets") and hasattr(base, "latents"):
        return EnvLatents(env)
    if isinstance(base, RandomMazeEnv):
        return RandomMazeLatents()
    if hasattr(base, "agent_pos") and hasattr(base, "grid"):
        return MiniGridLatents(env)
    raise ValueError(f"no latent reader for {type(base).__name__}: probes read MiniGrid and RandomMaze states")
