"""RandomMaze: a partially observable maze with a new random layout every episode.

The environment follows the ELSLLM paper (RandomMaze, Zuo 2018) and HELM's use of
mazelab: the maze size is drawn uniformly from ``5..25`` each episode, the layout is
made by mazelab's randomized algorithm, and the agent sees an egocentric 9x9 RGB crop.
"""
from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np

__all__ = ["AGENT_RGB", "FREE_RGB", "GOAL_RGB", "WALL_RGB", "RandomMazeEnv", "generate_maze"]

#: mazelab's colours
WALL_RGB = (160, 160, 160)
FREE_RGB = (224, 224, 224)
AGENT_RGB = (51, 153, 255)
GOAL_RGB = (51, 255, 51)

#: actions: up, down, left, right as (row, column) offsets
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int64)
ACTION_NAMES = ("up", "down", "left", "right")


def generate_maze(
    size: int,
    rng: np.random.Generator,
    complexity: float = 0.75,
    density: float = 0.75,
) -> np.ndarray:
    """Generates a maze with mazelab's randomized ("Wikipedia") algorithm.

    The shape is made odd (``(size // 2) * 2 + 1``), the border is wall, every cell with
    two odd coordinates is free, and walls grow as trees from even lattice points, so
    the free cells are always connected.

    Args:
        size: requested side length; the maze side is ``(size // 2) * 2 + 1``.
        rng: the generator to draw from (the env's ``np_random``).
        complexity: mazelab's complexity (length of each wall tree, relative).
        density: mazelab's density (number of wall trees, relative).

    Returns:
        A boolean ``(n, n)`` array, ``True`` where a wall is.

    Examples:
        >>> import numpy as np
        >>> maze = generate_maze(9, np.random.default_rng(0))
        >>> maze.shape, bool(maze[0].all()), bool(maze[1, 1])
        ((9, 9), True, False)
    """
    n = (size // 2) * 2 + 1
    n_complexity = int(complexity * (5 * (n + n)))
    n_density = int(density * ((n // 2) * (n // 2)))
    z = np.zeros((n, n), dtype=bool)
    z[0, :] = z[-1, :] = True
    z[:, 0] = z[:, -1] = True
    starts = rng.integers(0, n // 2 + 1, size=(n_density, 2)) * 2
    for x, y in starts.tolist():
        z[y, x] = True
        # One uniform draw per step of the walk picks the neighbour, as mazelab's
        # randint(0, len(neighbours)) does.
        for u in rng.random(n_complexity).tolist():
            neighbours = []
            if x > 1:
                neighbours.append((y, x - 2))
            if x < n - 2:
                neighbours.append((y, x + 2))
            if y > 1:
                neighbours.append((y - 2, x))
            if y < n - 2:
                neighbours.append((y + 2, x))
            if all(z[yy, xx] for yy, xx in neighbours):
                break  # every neighbour is wall: the rest of mazelab's walk changes nothing
            y_, x_ = neighbours[int(u * len(neighbours))]
            if not z[y_, x_]:
                z[y_, x_] = True
                z[y_ + (y - y_) // 2, x_ + (x - x_) // 2] = True
                x, y = x_, y_
    return z


def reachable(maze: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> bool:
    """Breadth-first search: is ``goal`` reachable from ``start`` through free cells."""
    n_rows, n_cols = maze.shape
    seen = np.zeros_like(maze)
    queue = deque([start])
    seen[start] = True
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            return True
        for dr, dc in MOVES:
            rr, cc = r + dr, c + dc
            if 0 <= rr < n_rows and 0 <= cc < n_cols and not maze[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                queue.append((rr, cc))
    return False


class RandomMazeEnv(gym.Env):
    """RandomMaze as a gymnasium env (registered as ``elsllm/RandomMaze-v0``).

    Each episode draws a maze side uniformly from ``min_size..max_size`` (default 5..25),
    generates the layout with :func:`generate_maze`, places the goal at the bottom-right
    interior cell ``(n-2, n-2)`` and the agent uniformly on another free cell.

    Observation: ``uint8`` array ``(view, view, 3)``, the egocentric RGB crop centred on
    the agent (not rotated), one pixel per cell; outside the maze is wall.
    Actions: ``0`` up, ``1`` down, ``2`` left, ``3`` right.
    Rewards (the ELSLLM paper's rules, ``illegal_move="terminate"``): an illegal move (into
    a wall or off the grid) gives ``-1`` and terminates; the goal gives ``+1`` and
    terminates; any other move gives ``-0.01``. The episode is truncated after
    ``max_steps`` (100) steps. With ``illegal_move="stay"`` (HELM's variant) the agent stays
    in place, receives ``-1`` and the episode goes on.

    ``info["success"]`` is ``True`` on the step that reaches the goal.

    Args:
        min_size: smallest maze side drawn.
        max_size: largest maze side drawn.
        view: side of the egocentric crop (odd).
        max_steps: steps before truncation.
        illegal_move: ``"terminate"`` (the paper) or ``"stay"`` (HELM).

    Examples:
        >>> env = RandomMazeEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype
        ((9, 9, 3), dtype('uint8'))
        >>> obs, reward, terminated, truncated, info = env.step(0)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        min_size: int = 5,
        max_size: int = 25,
        view: int = 9,
        max_steps: int = 100,
        illegal_move: str = "terminate",
        render_mode: str | None = None,
    ):
        if not (3 <= min_size <= max_size):
            raise ValueError(f"RandomMaze needs 3 <= min_size <= max_size, got {min_size}, {max_size}")
        if view < 1 or view % 2 == 0:
            raise ValueError(f"RandomMaze view must be a positive odd number, got {view}")
        if max_steps < 1:
            raise ValueError(f"RandomMaze max_steps must be >= 1, got {max_steps}")
        if illegal_move not in ("terminate", "stay"):
            raise ValueError(
                f"RandomMaze illegal_move must be 'terminate' (the paper) or 'stay' (HELM), got {illegal_move!r}"
            )
        self.min_size = min_size
        self.max_size = max_size
        self.view = view
        self.max_steps = max_steps
        self.illegal_move = illegal_move
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0, 255, (view, view, 3), dtype=np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        self._pad = view // 2
        self.maze: np.ndarray | None = None
        self.agent = np.zeros(2, dtype=np.int64)
        self.goal = np.zeros(2, dtype=np.int64)
        self._steps = 0
        self._canvas: np.ndarray | None = None

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        size = int(self.np_random.integers(self.min_size, self.max_size + 1))
        while True:
            maze = generate_maze(size, self.np_random)
            n = maze.shape[0]
            goal = (n - 2, n - 2)
            free = np.argwhere(~maze)
            free = free[(free[:, 0] != goal[0]) | (free[:, 1] != goal[1])]
            start = tuple(int(v) for v in free[int(self.np_random.integers(len(free)))])
            # The generator keeps the free cells connected; the check guards the invariant.
            if reachable(maze, start, goal):
                break
        self.maze = maze
        self.goal = np.asarray(goal, dtype=np.int64)
        self.agent = np.asarray(start, dtype=np.int64)
        self._steps = 0
        self._canvas = self._make_canvas()
        return self._observation(), {"success": False}

    def step(self, action):
        if self.maze is None:
            raise RuntimeError("RandomMaze: call reset() before step()")
        action = int(action)
        if not 0 <= action < 4:
            raise ValueError(f"RandomMaze action must be in 0..3 (up, down, left, right), got {action}")
        self._steps += 1
        target = self.agent + MOVES[action]
        n = self.maze.shape[0]
        legal = 0 <= target[0] < n and 0 <= target[1] < n and not self.maze[target[0], target[1]]
        terminated = False
        success = False
        if not legal:
            reward = -1.0
            terminated = self.illegal_move == "terminate"
        else:
            self.agent = target
            if (target == self.goal).all():
                reward, terminated, success = 1.0, True, True
            else:
                reward = -0.01
        truncated = (not terminated) and self._steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, {"success": success}

    def render(self):
        """Returns the whole maze as an RGB array (one pixel a cell)."""
        canvas = self._canvas.copy()
        p = self._pad
        canvas[self.agent[0] + p, self.agent[1] + p] = AGENT_RGB
        return canvas[p:-p or None, p:-p or None] if p else canvas

    # ------------------------------------------------------------------ helpers
    def _make_canvas(self) -> np.ndarray:
        """The padded RGB maze without the agent: walls, free cells and the goal."""
        p = self._pad
        n = self.maze.shape[0]
        canvas = np.empty((n + 2 * p, n + 2 * p, 3), dtype=np.uint8)
        canvas[:] = WALL_RGB
        inner = canvas[p : p + n, p : p + n]
        inner[~self.maze] = FREE_RGB
        inner[self.goal[0], self.goal[1]] = GOAL_RGB
        return canvas

    def _observation(self) -> np.ndarray:
        r, c = int(self.agent[0]), int(self.agent[1])
        # Padded coordinates of the agent are (r + p, c + p): the crop starts at (r, c).
        crop = self._canvas[r : r + self.view, c : c + self.view].copy()
        crop[self._pad, self._pad] = AGENT_RGB
        return crop
