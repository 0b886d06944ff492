"""The paper's figure layout: return curves per task on top, final-return bars below."""
from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping, Sequence

import numpy as np

from elsllm_rl.evaluation.plots import _frames_formatter, read_metrics, save_figure, smoothed_curve
from elsllm_rl.evaluation.statistics import bootstrap_ci

__all__ = ["TASK_ABBREVIATIONS", "plot_sweep", "plot_task_grid", "return_curve"]

#: the seed's task abbreviations (Figure 6)
TASK_ABBREVIATIONS = {
    "DoorKey-5x5": "DK5", "DoorKey-6x6": "DK6", "Dynamic-Obstacles-Random-6x6": "DOR", "FourRooms": "FR",
    "KeyCorridorS3R1": "KC", "RedBlueDoors-6x6": "RBD", "Unlock": "Unlock",
}


def return_curve(run_dir: str | pathlib.Path, grid: np.ndarray, smooth: int = 5) -> np.ndarray:
    """A run's episode return on a frame ``grid`` (:func:`~elsllm_rl.evaluation.plots.smoothed_curve`;
    NaN where the run never finished an episode)."""
    curve = smoothed_curve(read_metrics(run_dir), "episode_return", grid, smooth)
    return np.full(grid.shape, np.nan) if curve is None else curve


def _final(run_dir: pathlib.Path) -> float:
    return float(json.loads((pathlib.Path(run_dir) / "summary.json").read_text())["final_return"])


def plot_task_grid(
    runs: Mapping[str, Mapping[str, Sequence[str | pathlib.Path]]],
    out: str | pathlib.Path,
    title: str | None = None,
    frames_per_iteration: Mapping[str, int] | None = None,
) -> pathlib.Path:
    """One column per task: return curves (mean over seeds and its 95% bootstrap band)
    above, bars of the final return (last 20,480 frames, mean over seeds with 95%
    bootstrap whiskers) below; agents share colours across panels.

    Args:
        runs: ``{task: {agent: [run directories (seeds)]}}``.
        out: the PNG path.
        title: figure title (say the budget).
        frames_per_iteration: ``{task: frames}``: a second x-axis in PPO iterations
            (epochs, as the seed counts them) of this many frames.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(runs)
    agents = sorted({a for per_task in runs.values() for a in per_task})
    colours = {a: f"C{i}" for i, a in enumerate(agents)}
    fig, axes = plt.subplots(2, len(tasks), figsize=(3.3 * len(tasks), 5.6), squeeze=False)
    for col, task in enumerate(tasks):
        top, bottom = axes[0, col], axes[1, col]
        for agent in agents:
            dirs = list(runs[task].get(agent, []))
            if not dirs:
                continue
            end = min(read_metrics(d)["frames"].max() for d in dirs)
            grid = np.linspace(0, end, 150)
            curves = np.stack([return_curve(d, grid) for d in dirs])
            mean = np.nanmean(curves, 0)
            top.plot(grid, mean, color=colours[agent], label=f"{agent} (n={len(dirs)})", lw=1.4)
            if len(dirs) > 1:
                band = np.array([bootstrap_ci(curves[:, i][~np.isnan(curves[:, i])])[1:] for i in range(len(grid))])
                top.fill_between(grid, band[:, 0], band[:, 1], color=colours[agent], alpha=0.2, lw=0)
        top.set_title(TASK_ABBREVIATIONS.get(task, task), fontsize=10)
        top.set_xlabel("environment frames", fontsize=8)
        top.xaxis.set_major_formatter(_frames_formatter())
        top.tick_params(labelsize=7)
        if frames_per_iteration and task in frames_per_iteration:
            per = frames_per_iteration[task]
            sec = top.secondary_xaxis("top", functions=(lambda f, p=per: f / p, lambda e, p=per: e * p))
            sec.set_xlabel("PPO epochs", fontsize=7)
            sec.tick_params(labelsize=6)
        names, means, errs = [], [], []
        for agent in agents:
            dirs = list(runs[task].get(agent, []))
            if not dirs:
                continue
            finals = [_final(d) for d in dirs]
            mean, low, high = bootstrap_ci(finals)
            names.append(agent)
            means.append(mean)
            errs.append((mean - low, high - mean))
        x = np.arange(len(names))
        bottom.bar(x, means, color=[colours[a] for a in names],
                   yerr=np.array(errs).T if errs else None, capsize=3)
        bottom.set_xticks(x, names, rotation=45, ha="right", fontsize=7)
        bottom.set_ylabel("final return", fontsize=8)
        bottom.tick_params(labelsize=7)
        if col == 0:
            top.set_ylabel("episode return", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, [label.split(" (")[0] for label in labels], loc="upper center", ncol=len(agents),
                   fontsize=8, bbox_to_anchor=(0.5, 1.0))
    if title:
        fig.suptitle(title, fontsize=9, y=0.95)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return save_figure(fig, out)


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
                aucs = [float(r["auc"]) for r in rows if r["task"] == task and r["agent"] == agent
                        and r["config"] == config]
                if aucs:
                    ax.bar(pos, np.mean(aucs), color=f"C{ai}", width=0.8)
                    ax.plot([pos] * len(aucs), aucs, "k.", ms=4)
                x.append(pos)
                labels.append(f"{agent}: {config}")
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
