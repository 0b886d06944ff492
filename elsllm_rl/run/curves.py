"""Training curves of run directories: return, episode length and success rate against frames."""
from __future__ import annotations

import pathlib
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from elsllm_rl.run.metrics import read_metrics

__all__ = ["AGENT_NAMES", "agent_name", "plot_runs", "save_figure", "smoothed_curve"]

#: the agents' names as the paper writes them (legends and bar labels; runs keep the registry's names)
AGENT_NAMES = {
    "ppo": "PPO", "lstm_ppo": "LSTM-PPO", "dtqn": "DTQN", "helm": "HELM", "elsllm": "ELSLLM",
    "elsllm_train_input": "ELSLLM-TrainInput", "elsllm_train_llm": "ELSLLM-TrainLLM",
}


def agent_name(agent: str) -> str:
    """The paper's name of a registered agent (``"lstm_ppo"`` -> ``"LSTM-PPO"``); others unchanged.

    Examples:
        >>> agent_name("elsllm_train_llm"), agent_name("my_agent")
        ('ELSLLM-TrainLLM', 'my_agent')
    """
    return AGENT_NAMES.get(agent, agent)


_PANELS = (("episode_return", "episode return"), ("episode_length", "episode length"), ("success_rate", "success rate"))


def _label(run_dir: pathlib.Path, label_by: str | None = None) -> str:
    import json

    summary = run_dir / "summary.json"
    if summary.is_file():
        s = json.loads(summary.read_text())
        label = f"{agent_name(str(s.get('agent')))} {s.get('env')}"
    else:
        label = run_dir.name.rsplit("_s", 1)[0]
    if label_by is not None:
        config = run_dir / "config.json"
        value = json.loads(config.read_text()).get(label_by) if config.is_file() else None
        label += f" {label_by}={value}"
    return label


def _frames_formatter():
    """Tick labels 0, 50k, 1.5M: full frame counts run into each other."""
    from matplotlib.ticker import FuncFormatter

    def label(x, _pos):
        if abs(x) >= 1e6:
            return f"{x / 1e6:g}M"
        return f"{x / 1e3:g}k" if x else "0"

    return FuncFormatter(label)


def smoothed_curve(metrics: dict[str, np.ndarray], key: str, grid: np.ndarray, smooth: int = 5) -> np.ndarray | None:
    """A metrics column on a frame ``grid``: iterations without a value filled from their
    neighbours, a trailing moving average over ``smooth`` iterations, interpolated to the
    grid; ``None`` when the column has no value at all."""
    y = metrics[key].copy()
    ok = ~np.isnan(y)
    if not ok.any():
        return None
    y = np.interp(np.arange(len(y)), np.flatnonzero(ok), y[ok])
    if smooth > 1 and len(y) >= smooth:
        y = np.convolve(np.pad(y, (smooth - 1, 0), mode="edge"), np.ones(smooth) / smooth, mode="valid")
    return np.interp(grid, metrics["frames"], y)


def save_figure(fig, out: str | pathlib.Path) -> pathlib.Path:
    """Writes ``fig`` to the PNG ``out`` (its folder made as needed) and closes it."""
    import matplotlib.pyplot as plt

    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_runs(
    run_dirs: Sequence[str | pathlib.Path], out: str | pathlib.Path, smooth: int = 5, title: str | None = None,
    label_by: str | None = None,
):
    """Draws one curve per group of runs (runs of one agent and env: mean and min-max band
    over seeds, on a common frame grid) in three panels, and saves a PNG.

    Args:
        run_dirs: run directories holding ``metrics.csv``.
        out: the PNG path.
        smooth: moving-average window in iterations.
        title: figure title.
        label_by: also group by this key of each run's ``config.json`` (e.g. ``collector``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict[str, np.ndarray]]] = defaultdict(list)
    for d in run_dirs:
        d = pathlib.Path(d)
        groups[_label(d, label_by)].append(read_metrics(d))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    styles = ("-", "--", ":", "-.")  # curves that coincide stay visible
    for i, (label, runs) in enumerate(sorted(groups.items())):
        top = min(r["frames"].max() for r in runs)
        grid = np.linspace(0, top, 200)
        for ax, (key, name) in zip(axes, _PANELS):
            curves = [c for c in (smoothed_curve(r, key, grid, smooth) for r in runs) if c is not None]
            if not curves:
                continue
            c = np.stack(curves)
            line = ax.plot(grid, c.mean(0), styles[i % len(styles)], label=f"{label} (n={len(curves)})")[0]
            if len(curves) > 1:
                ax.fill_between(grid, c.min(0), c.max(0), color=line.get_color(), alpha=0.2)
            ax.set_xlabel("environment frames")
            ax.xaxis.set_major_formatter(_frames_formatter())
            ax.set_title(name)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out)
