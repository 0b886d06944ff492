from __future__ import annotations

import numpy as np
import pytest

from elsllm_rl.envs.random_maze import (
    AGENT_RGB,
    FREE_RGB,
    GOAL_RGB,
    WALL_RGB,
    RandomMazeEnv,
    generate_maze,
    reachable,
)

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def _set_layout(env: RandomMazeEnv, maze: np.ndarray, agent, goal) -> None:
    env.reset(seed=0)
    env.maze = maze.astype(bool)
    env.agent = np.asarray(agent)
    env.goal = np.asarray(goal)
    env._steps = 0
    env._canvas = env._make_canvas()


# A 5x5 layout with a free border cell at (0, 2) so that an agent can try to leave the grid.
LAYOUT = np.array(
    [
        [1, 1, 0, 1, 1],
        [1, 0, 0, 0, 1],
        [1, 0, 1, 0, 1],
        [1, 0, 0, 0, 1],
        [1, 1, 1, 1, 1],
    ]
)


def test_wall_hit_gives_minus_one_and_terminates():
    env = RandomMazeEnv()
    _set_layout(env, LAYOUT, (1, 1), (3, 3))
    obs, reward, terminated, truncated, info = env.step(LEFT)  # (1, 0) is wall
    assert reward == -1.0 and terminated and not truncated and not info["success"]


def test_leaving_the_grid_gives_minus_one_and_terminates():
    env = RandomMazeEnv()
    _set_layout(env, LAYOUT, (1, 2), (3, 3))
    assert env.step(UP)[1:3] == (-0.01, False)  # onto the free border cell (0, 2)
    obs, reward, terminated, truncated, info = env.step(UP)  # off the grid
    assert reward == -1.0 and terminated and not truncated


def test_goal_gives_plus_one_terminates_and_succeeds():
    env = RandomMazeEnv()
    _set_layout(env, LAYOUT, (1, 1), (3, 3))
    rewards = [env.step(a)[1] for a in (DOWN, DOWN)]
    assert rewards == [-0.01, -0.01]
    obs, reward, terminated, truncated, info = env.step(RIGHT)
    assert (reward, terminated) == (-0.01, False)
    obs, reward, terminated, truncated, info = env.step(RIGHT)
    assert reward == 1.0 and terminated and not truncated and info["success"]


def test_time_out_after_100_steps():
    env = RandomMazeEnv()
    _set_layout(env, LAYOUT, (1, 1), (3, 3))
    for t in range(1, 101):
        obs, reward, terminated, truncated, _ = env.step(RIGHT if t % 2 else LEFT)
        assert reward == -0.01 and not terminated
        assert truncated == (t == 100)


def test_helm_variant_stays_in_place_without_terminating():
    env = RandomMazeEnv(illegal_move="stay")
    _set_layout(env, LAYOUT, (1, 1), (3, 3))
    obs, reward, terminated, truncated, _ = env.step(LEFT)
    assert reward == -1.0 and not terminated and not truncated
    assert tuple(env.agent) == (1, 1)


def test_sizes_cover_5_to_25_and_goal_is_reachable():
    env = RandomMazeEnv()
    shapes = set()
    for seed in range(300):
        env.reset(seed=seed)
        n = env.maze.shape[0]
        shapes.add(n)
        assert env.maze.shape == (n, n) and n % 2 == 1
        assert tuple(env.goal) == (n - 2, n - 2)
        assert not env.maze[tuple(env.agent)] and tuple(env.agent) != tuple(env.goal)
        assert reachable(env.maze, tuple(env.agent), tuple(env.goal))
    assert shapes == set(range(5, 26, 2))


def test_generator_structure():
    rng = np.random.default_rng(3)
    for size in (5, 6, 13, 25):
        maze = generate_maze(size, rng)
        n = (size // 2) * 2 + 1
        assert maze.shape == (n, n)
        assert maze[0].all() and maze[-1].all() and maze[:, 0].all() and maze[:, -1].all()
        assert not maze[1::2, 1::2].any()  # odd/odd cells are free
        free = np.argwhere(~maze)
        assert all(reachable(maze, tuple(free[0]), tuple(c)) for c in free)


def test_crop_is_egocentric_and_not_rotated():
    env = RandomMazeEnv()
    obs, _ = env.reset(seed=5)
    assert obs.shape == (9, 9, 3) and obs.dtype == np.uint8
    assert tuple(obs[4, 4]) == AGENT_RGB
    r, c = env.agent
    n = env.maze.shape[0]
    for dr in range(-4, 5):
        for dc in range(-4, 5):
            rr, cc = r + dr, c + dc
            if (dr, dc) == (0, 0):
                continue
            if not (0 <= rr < n and 0 <= cc < n) or env.maze[rr, cc]:
                expected = WALL_RGB
            elif (rr, cc) == tuple(env.goal):
                expected = GOAL_RGB
            else:
                expected = FREE_RGB
            assert tuple(obs[4 + dr, 4 + dc]) == expected
    # A legal move shifts the view by one cell the other way (the crop is not rotated).
    for action, (dr, dc) in zip((UP, DOWN, LEFT, RIGHT), ((-1, 0), (1, 0), (0, -1), (0, 1))):
        if not env.maze[r + dr, c + dc]:
            new_obs = env.step(action)[0]
            old_view = obs.copy()
            old_view[4, 4] = FREE_RGB  # the agent left this cell
            shifted = np.roll(old_view, (-dr, -dc), axis=(0, 1))
            keep = np.ones((9, 9), dtype=bool)
            keep[4, 4] = False  # the agent's new cell
            rows = slice(0, 8) if dr > 0 else slice(1, 9) if dr < 0 else slice(0, 9)
            cols = slice(0, 8) if dc > 0 else slice(1, 9) if dc < 0 else slice(0, 9)
            np.testing.assert_array_equal(new_obs[rows, cols][keep[rows, cols]], shifted[rows, cols][keep[rows, cols]])
            break
    else:
        pytest.fail("the agent has no free neighbour")


def test_same_seed_same_maze():
    a, b = RandomMazeEnv(), RandomMazeEnv()
    for seed in (0, 1, 42):
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        np.testing.assert_array_equal(a.maze, b.maze)
        np.testing.assert_array_equal(oa, ob)
        assert tuple(a.agent) == tuple(b.agent)
    a.reset(seed=0)
    c = RandomMazeEnv()
    c.reset(seed=1)
    assert a.maze.shape != c.maze.shape or not np.array_equal(a.maze, c.maze)


def test_global_numpy_state_is_not_used():
    env = RandomMazeEnv()
    np.random.seed(0)
    env.reset(seed=7)
    first = env.maze.copy()
    np.random.seed(123)
    env.reset(seed=7)
    np.testing.assert_array_equal(first, env.maze)


@pytest.mark.parametrize(
    "kwargs", [dict(min_size=10, max_size=5), dict(view=4), dict(illegal_move="bounce"), dict(max_steps=0)]
)
def test_bad_options(kwargs):
    with pytest.raises(ValueError):
        RandomMazeEnv(**kwargs)
