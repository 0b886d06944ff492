from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from elsllm_rl.analysis.figures import (
    _bars,
    metric_curve,
    plot_metric_panels,
    plot_task_grid,
)


def _run(root: pathlib.Path, name: str, returns: list[float]) -> pathlib.Path:
    d = root / name
    d.mkdir(parents=True)
    rows = ["frames,episode_return,episode_length,success_rate"]
    rows += [f"{(i + 1) * 2048},{r},{30 - i},{(r + 1) / 2}" for i, r in enumerate(returns)]
    (d / "metrics.csv").write_text("\n".join(rows) + "\n")
    (d / "summary.json").write_text(
        json.dumps(
            {
                "final_return": returns[-1],
                "final_episode_length": 30.0 - len(returns),
                "final_success_rate": (returns[-1] + 1) / 2,
            }
        )
    )
    return d


def test_metric_curve_reads_any_column_and_is_nan_without_values(tmp_path):
    d = _run(tmp_path, "a", [-1.0, -1.0, 0.5, 0.5, 0.5])
    grid = np.array([2048.0, 10240.0])
    np.testing.assert_allclose(metric_curve(d, grid, "episode_length", smooth=1), [30.0, 26.0])
    (d / "metrics.csv").write_text("frames,episode_return\n2048,\n4096,\n")
    assert np.isnan(metric_curve(d, grid)).all()


def test_figure5_panels_and_the_task_grid_are_written(tmp_path):
    runs = {
        "ppo": [_run(tmp_path, f"ppo{s}", [-1.0, -0.5, 0.2 + 0.1 * s]) for s in range(3)],
        "elsllm": [_run(tmp_path, f"els{s}", [-1.0, 0.5, 0.9]) for s in range(3)],
    }
    out = plot_metric_panels(runs, tmp_path / "fig5.png", title="RandomMaze", frames_per_iteration=2048)
    assert out.is_file() and out.stat().st_size > 10_000
    out = plot_task_grid({"RandomMaze": runs, "Unlock": {"ppo": runs["ppo"]}}, tmp_path / "grid.png")
    assert out.is_file()


def test_the_task_grid_draws_a_floor_line_on_both_panels_of_its_task(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from elsllm_rl.analysis import figures

    saved = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, out: saved.append(fig) or pathlib.Path(out))
    runs = {"ppo": [_run(tmp_path, f"ppo{s}", [-1.0, -0.5, 0.2 + 0.1 * s]) for s in range(3)]}
    plot_task_grid({"A": runs, "B": runs}, tmp_path / "grid.png", floors={"B": 0.25})
    axes = np.array(saved[0].axes[:4]).reshape(2, 2)  # rows: the tops of A and B, then their bottoms

    def dashed(ax):
        return [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"]

    assert dashed(axes[0, 0]) == [] and dashed(axes[1, 0]) == []
    assert dashed(axes[0, 1]) == [0.25] and dashed(axes[1, 1]) == [0.25]
    plt.close(saved[0])
    with pytest.raises(ValueError, match="floors for task.s. with no runs: C; tasks with runs: A, B"):
        plot_task_grid({"A": runs, "B": runs}, tmp_path / "grid.png", floors={"C": 1.0})


def test_the_task_grid_legend_names_every_agent_and_the_floor_once_whichever_panel_draws_them(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from elsllm_rl.analysis import figures

    saved = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, out: saved.append(fig) or pathlib.Path(out))
    ppo = [_run(tmp_path, f"ppo{s}", [-1.0, 0.2]) for s in range(2)]
    els = [_run(tmp_path, f"els{s}", [-1.0, 0.5]) for s in range(3)]
    # the first task lacks ELSLLM and has no floor: both come from the second task's panels
    plot_task_grid(
        {"A": {"ppo": ppo}, "B": {"ppo": ppo[:1], "elsllm": els}},
        tmp_path / "grid.png",
        floors={"B": 0.0},
        floor_label="random",
    )
    (legend,) = saved[0].legends
    assert [t.get_text() for t in legend.get_texts()] == ["ELSLLM", "PPO", "random"]
    plt.close(saved[0])


def test_bars_mark_an_agent_with_one_seed_and_draw_it_no_whisker():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    labels = _bars(
        ax,
        {"ppo": [0.2, 0.4, 0.3], "elsllm": [0.5], "dtqn": [float("nan")]},
        {"ppo": "C0", "elsllm": "C1", "dtqn": "C2"},
        "final return",
    )
    assert labels == ["PPO", "ELSLLM (1 seed)", "DTQN (no value)"]  # the paper's names
    bars = next(c for c in ax.containers if isinstance(c, matplotlib.container.BarContainer))
    whiskers = bars.errorbar.lines[2][0].get_segments()
    assert whiskers[0][0][1] < 0.3 < whiskers[0][1][1]  # ppo: an interval around its mean
    assert all(len(w) == 0 for w in whiskers[1:])  # one seed or none: no whisker
    plt.close(fig)
