"""The paper's figure layout: return curves per task on top, final-return bars below."""
from __future__ import annotations

import json
import pathlib
import textwrap
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from elsllm_rl.analysis.statistics import bootstrap_ci
from elsllm_rl.run.curves import (
    AGENT_NAMES,
    _frames_formatter,
    agent_name,
    read_metrics,
    save_figure,
    smoothed_curve,
)

__all__ = [
    "AGENT_NAMES",
    "TASK_ABBREVIATIONS",
    "agent_name",
    "metric_curve",
    "plot_metric_panels",
    "plot_sweep",
    "plot_task_grid",
]

#: the paper's task abbreviations (Figure 6)
TASK_ABBREVIATIONS = {
    "DoorKey-5x5": "DK5",
    "DoorKey-6x6": "DK6",
    "Dynamic-Obstacles-Random-6x6": "DOR",
    "FourRooms": "FR",
    "KeyCorridorS3R1": "KC",
    "RedBlueDoors-6x6": "RBD",
    "Unlock": "Unlock",
}


def metric_curve(
    run_dir: str | pathlib.Path, grid: np.ndarray, key: str = "episode_return", smooth: int = 5
) -> np.ndarray:
    """A run's metrics column (the episode return by default) on a frame ``grid``
    (:func:`~elsllm_rl.run.curves.smoothed_curve`; NaN where the run never finished
    an episode)."""
    curve = smoothed_curve(read_metrics(run_dir), key, grid, smooth)
    return np.full(grid.shape, np.nan) if curve is None else curve


def _final(run_dir: pathlib.Path, key: str = "final_return") -> float:
    value = json.loads((pathlib.Path(run_dir) / "summary.json").read_text()).get(key)
    return float("nan") if value is None else float(value)


def _curves(
    ax,
    dirs: Sequence[str | pathlib.Path],
    key: str,
    colour: str,
    label: str,
    transform: Callable[[np.ndarray], np.ndarray] | None = None,
) -> None:
    """The mean over seeds of a metrics column and its 95% bootstrap band, on ``ax``."""
    end = min(read_metrics(d)["frames"].max() for d in dirs)
    grid = np.linspace(0, end, 150)
    curves = np.stack([metric_curve(d, grid, key) for d in dirs])
    if transform is not None:
        curves = transform(curves)
    ax.plot(grid, np.nanmean(curves, 0), color=colour, label=f"{agent_name(label)} (n={len(dirs)})", lw=1.4)
    if len(dirs) > 1:
        band = np.array([bootstrap_ci(curves[:, i][~np.isnan(curves[:, i])])[1:] for i in range(len(grid))])
        ax.fill_between(grid, band[:, 0], band[:, 1], color=colour, alpha=0.2, lw=0)


def _bars(ax, finals: Mapping[str, Sequence[float]], colours: Mapping[str, str], ylabel: str) -> list[str]:
    """Bars of each agent's mean over seeds, with 95% bootstrap whiskers.

    An agent with one seed gets no whisker (a one-value bootstrap is a point, not an
    interval) and its tick label says ``(1 seed)``. Returns the tick labels.
    """
    names, labels, means, errs = list(finals), [], [], []
    for agent, values in finals.items():
        kept = [v for v in values if not np.isnan(v)]
        mean, low, high = bootstrap_ci(kept)
        name = agent_name(agent)
        labels.append({0: f"{name} (no value)", 1: f"{name} (1 seed)"}.get(len(kept), name))
        means.append(mean)
        errs.append((mean - low, high - mean) if len(kept) > 1 else (np.nan, np.nan))
    x = np.arange(len(names))
    ax.bar(x, means, color=[colours[a] for a in names], yerr=np.array(errs).T if errs else None, capsize=3)
    ax.set_xticks(x, labels, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    return labels


def _epoch_axis(ax, frames_per_iteration: int) -> None:
    sec = ax.secondary_xaxis(
        "top", functions=(lambda f, p=frames_per_iteration: f / p, lambda e, p=frames_per_iteration: e * p)
    )
    sec.set_xlabel("PPO epochs", fontsize=7)
    sec.tick_params(labelsize=6)


def _legend_entries(axes, agents: Sequence[str]) -> dict[str, object]:
    """``{name: handle}`` for one legend over every panel: each agent once (in ``agents``'
    order, whichever panel draws it: a task may lack an agent's runs), then any other
    line, such as a floor, once."""
    found: dict[str, object] = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            found.setdefault(label.split(" (")[0], handle)
    names = [agent_name(a) for a in agents]
    return dict(sorted(found.items(), key=lambda kv: names.index(kv[0]) if kv[0] in names else len(names)))


def _finish(fig, axes, agents: Sequence[str], title: str | None, out: str | pathlib.Path) -> pathlib.Path:
    """One legend for every panel (:func:`_legend_entries`), the title, the PNG."""
    entries = _legend_entries(axes, agents)
    if entries:
        fig.legend(
            list(entries.values()),
            list(entries),
            loc="upper center",
            ncol=len(entries),
            fontsize=8,
            bbox_to_anchor=(0.5, 1.0),
        )
    if title:  # wrapped to the figure's width (about 16 characters an inch at this size)
        width = fig.get_size_inches()[0]
        fig.suptitle(textwrap.fill(title, width=max(20, int(width * 16))), fontsize=9, y=0.95)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return save_figure(fig, out)


def plot_task_grid(
    runs: Mapping[str, Mapping[str, Sequence[str | pathlib.Path]]],
    out: str | pathlib.Path,
    title: str | None = None,
    frames_per_iteration: Mapping[str, int] | None = None,
    floors: Mapping[str, float] | None = None,
    floor_label: str = "uniform-random policy",
) -> pathlib.Path:
    """One column per task: return curves (mean over seeds and its 95% bootstrap band)
    above, bars of the final return (last 20,480 frames, mean over seeds with 95%
    bootstrap whiskers) below; agents share colours across panels.

    Args:
        runs: ``{task: {agent: [run directories (seeds)]}}``.
        out: the PNG path.
        title: figure title (say the budget).
        frames_per_iteration: ``{task: frames}``: a second x-axis in PPO iterations
            (epochs, as the paper counts them) of this many frames.
        floors: ``{task: return}``: a reference return drawn as a dashed grey line
            across both of the task's panels, such as the uniform-random policy's mean
            (Figure 7's floor: a run on it has learned nothing random play does not get).
        floor_label: the floor line's name in the legend.

    Raises:
        ValueError: a task of ``floors`` has no runs.

    Examples:
        >>> import pathlib, tempfile
        >>> from elsllm_rl.analysis.figures import plot_task_grid
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "metrics.csv").write_text("frames,episode_return\\n2048,1.0\\n4096,3.0\\n")
        >>> _ = (d / "summary.json").write_text('{"final_return": 3.0}')
        >>> plot_task_grid({"procgen:maze": {"ppo": [d]}}, d / "grid.png",
        ...                floors={"procgen:maze": 2.5}).name
        'grid.png'
    """
    unknown = sorted(set(floors or {}) - set(runs))
    if unknown:
        raise ValueError(
            f"floors for task(s) with no runs: {', '.join(unknown)}; tasks with runs: {', '.join(runs) or 'none'}"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(runs)
    agents = sorted({a for per_task in runs.values() for a in per_task})
    colours = {a: f"C{i}" for i, a in enumerate(agents)}
    # wide enough for the one-row legend of every agent when there are few tasks
    width = max(3.3 * len(tasks), 2.2 * len(agents))
    fig, axes = plt.subplots(2, len(tasks), figsize=(width, 5.6), squeeze=False)
    for col, task in enumerate(tasks):
        top, bottom = axes[0, col], axes[1, col]
        present = [a for a in agents if runs[task].get(a)]
        for agent in present:
            _curves(top, list(runs[task][agent]), "episode_return", colours[agent], agent)
        top.set_title(TASK_ABBREVIATIONS.get(task, task), fontsize=10)
        top.set_xlabel("environment frames", fontsize=8)
        top.xaxis.set_major_formatter(_frames_formatter())
        top.tick_params(labelsize=7)
        if frames_per_iteration and task in frames_per_iteration:
            _epoch_axis(top, frames_per_iteration[task])
        _bars(bottom, {a: [_final(d) for d in runs[task][a]] for a in present}, colours, "final return")
        if floors and task in floors:
            for ax in (top, bottom):
                ax.axhline(floors[task], color="0.45", ls="--", lw=1.0, zorder=3, label=floor_label)
        if col == 0:
            top.set_ylabel("episode return", fontsize=8)
    return _finish(fig, axes, agents, title, out)


#: the metrics of the paper's Figure 5: (metrics.csv column, summary.json key, axis label)
FIGURE5_METRICS = (
    ("episode_return", "final_return", "episode reward"),
    ("episode_length", "final_episode_length", "episode length"),
    ("success_rate", "final_success_rate", "success rate"),
)


def plot_metric_panels(
    runs: Mapping[str, Sequence[str | pathlib.Path]],
    out: str | pathlib.Path,
    title: str | None = None,
    metrics: Sequence[tuple[str, str, str]] = FIGURE5_METRICS,
    exp_reward: bool = True,
    frames_per_iteration: int | None = None,
) -> pathlib.Path:
    """The paper's Figure 5 layout for one task: one column per metric (episode reward,
    episode length, success rate), curves over frames (mean over seeds, 95% bootstrap band)
    on top and bars of the final-20,480-frame value (mean over seeds, 95% bootstrap
    whiskers) below.

    With ``exp_reward`` the reward is drawn as ``exp(R)``, as the paper does for RandomMaze
    (whose returns go down to -1): the exponential of each run's mean return, per point of
    the curve and for the final value.

    Args:
        runs: ``{agent: [run directories (seeds)]}``.
        out: the PNG path.
        title: figure title (say the task and the budget).
        metrics: ``(metrics.csv column, summary.json key, label)`` per column.
        exp_reward: draw ``episode_return`` as ``exp(R)``.
        frames_per_iteration: a second x-axis in PPO epochs of this many frames.

    Examples:
        >>> import json, pathlib, tempfile
        >>> d = pathlib.Path(tempfile.mkdtemp()) / "ppo_RandomMaze_s0"; d.mkdir()
        >>> _ = (d / "metrics.csv").write_text("frames,episode_return,episode_length,success_rate\\n"
        ...                                    "2048,-0.5,30,0.2\\n4096,0.2,20,0.6\\n")
        >>> _ = (d / "summary.json").write_text(json.dumps(
        ...     {"final_return": 0.2, "final_episode_length": 20, "final_success_rate": 0.6}))
        >>> plot_metric_panels({"ppo": [d]}, d.parent / "fig5.png").name
        'fig5.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = sorted(a for a in runs if runs[a])
    colours = {a: f"C{i}" for i, a in enumerate(agents)}
    fig, axes = plt.subplots(2, len(metrics), figsize=(3.4 * len(metrics), 5.6), squeeze=False)
    for col, (column, final_key, label) in enumerate(metrics):
        top, bottom = axes[0, col], axes[1, col]
        exp = exp_reward and column == "episode_return"
        shown = f"exp({label})" if exp else label
        for agent in agents:
            _curves(top, list(runs[agent]), column, colours[agent], agent, np.exp if exp else None)
        top.set_title(shown, fontsize=10)
        top.set_xlabel("environment frames", fontsize=8)
        top.xaxis.set_major_formatter(_frames_formatter())
        top.tick_params(labelsize=7)
        if frames_per_iteration:
            _epoch_axis(top, frames_per_iteration)
        finals = {a: [_final(d, final_key) for d in runs[a]] for a in agents}
        if exp:
            finals = {a: list(np.exp(v)) for a, v in finals.items()}
        _bars(bottom, finals, colours, f"final {shown}")
    return _finish(fig, axes, agents, title, out)


def plot_sweep(rows: Sequence[Mapping], out: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """The tuning sweep at a glance: one panel per task, for each agent a bar per
    configuration (mean AUC over seeds) with each seed's AUC as a dot.

    Args:
        rows: ``{"agent", "config", "task", "seed", "auc"}`` per finished run (``sweep.csv``).
        out: the PNG path.
        title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    configs = {a: list(dict.fromkeys(r["config"] for r in rows if r["agent"] == a)) for a in agents}
    bars = sum(len(c) for c in configs.values())
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(7.0, 1.5 + 0.45 * bars * len(tasks)), 4.4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        x, labels, pos = [], [], 0.0
        for ai, agent in enumerate(agents):
            for config in configs[agent]:
                aucs = [
                    float(r["auc"]) for r in rows if r["task"] == task and r["agent"] == agent and r["config"] == config
                ]
                if aucs:
                    ax.bar(pos, np.mean(aucs), color=f"C{ai}", width=0.8)
                    ax.plot([pos] * len(aucs), aucs, "k.", ms=4)
                x.append(pos)
                labels.append(f"{agent_name(agent)}: {config}")
                pos += 1
            pos += 0.6
        ax.set_xticks(x, labels, rotation=70, ha="right", fontsize=6)
        ax.set_title(TASK_ABBREVIATIONS.get(task, task), fontsize=9)
        ax.set_ylabel("AUC (mean return over the run)", fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out)
