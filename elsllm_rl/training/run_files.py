"""What a run writes: its directory, metrics.csv, extra loggers and the summary."""
from __future__ import annotations

import csv
import math
import pathlib

import torch

from elsllm_rl.evaluation.episodes import EpisodeLog
from elsllm_rl.training.checkpoint import load_checkpoint, write_json

__all__ = [
    "METRIC_COLUMNS", "MetricsWriter", "Progress", "close_loggers", "default_run_dir", "extra_loggers", "log_row",
    "mean_or_nan",
    "prepare_run_dir", "start_run_dir", "write_summary",
]

#: the columns of metrics.csv, in order
METRIC_COLUMNS = (
    "iteration", "frames", "fps", "episode_return", "episode_length", "success_rate", "episodes",
    "loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx", "clip_fraction",
    "lr", "ent_coef", "epsilon", "q_mean", "time_collect", "time_update",
)


def default_run_dir(cfg: dict) -> pathlib.Path:
    env = str(cfg["env"]).replace("/", "-").replace(":", "-")
    return pathlib.Path("runs") / f"{cfg['agent']}_{env}_s{cfg['seed']}"


def mean_or_nan(x: torch.Tensor) -> float:
    return float(x.mean()) if x.numel() else float("nan")


class MetricsWriter:
    def __init__(self, path: pathlib.Path, keep_until_iteration: int | None):
        self.path = path
        rows = []
        if keep_until_iteration is not None and path.is_file():
            # resuming: keep the rows the checkpoint covers, drop the ones after it
            with path.open() as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= keep_until_iteration]
        self.file = path.open("w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=METRIC_COLUMNS)
        self.writer.writeheader()
        for r in rows:
            self.writer.writerow(r)
        self.file.flush()

    def write(self, row: dict) -> None:
        self.writer.writerow({k: row.get(k, "") for k in METRIC_COLUMNS})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def extra_loggers(cfg: dict, run_dir: pathlib.Path):
    """TorchRL loggers of ``cfg["loggers"]`` writing under ``run_dir``.

    ``tensorboard`` writes event files to ``run_dir/<run name>/``; ``wandb`` logs to
    W&B under ``run_dir/wandb/`` and reads its usual variables (``WANDB_PROJECT``;
    ``WANDB_MODE=offline`` keeps the run on disk for a later ``wandb sync``).
    """
    loggers = []
    for name in cfg.get("loggers") or []:
        from torchrl.record.loggers import get_logger

        loggers.append(get_logger(name, logger_name=str(run_dir), experiment_name=run_dir.name))
    return loggers


def close_loggers(loggers) -> None:
    """Flushes and closes the extra loggers (a W&B run is finished)."""
    for lg in loggers:
        lg.close()


def log_row(loggers, row: dict, frames: int) -> None:
    """Sends the numeric entries of a metrics row to the extra loggers."""
    for lg in loggers:
        for k, v in row.items():
            if isinstance(v, (int, float)) and not math.isnan(v):
                lg.log_scalar(k, v, step=frames)


def write_summary(cfg: dict, run_dir: pathlib.Path, frames: int, episodes: EpisodeLog) -> dict:
    """summary.json (the final-window figures) and curves.png of a finished run."""
    import logging

    summary = {
        "agent": cfg["agent"],
        "env": cfg["env"],
        "seed": cfg["seed"],
        "frames": frames,
        "final_window": cfg["final_window"],
        **episodes.final(frames, cfg["final_window"]),
        "run_dir": str(run_dir),
    }
    write_json(run_dir / "summary.json", summary)
    try:
        from elsllm_rl.evaluation.plots import plot_runs

        summary["curves"] = str(plot_runs([run_dir], run_dir / "curves.png", title=f"{cfg['agent']} on {cfg['env']}"))
    except (ValueError, FileNotFoundError) as err:  # no rows yet
        logging.getLogger(__name__).warning("no curves: %s", err)
    return summary


def prepare_run_dir(cfg: dict) -> tuple[pathlib.Path, dict | None]:
    """The run directory and, with ``resume=``, the checkpoint to continue from.

    Reads only: nothing is written until :func:`start_run_dir`, which a loop calls once
    its env and networks are built, so a run that fails to start leaves an existing
    directory as it was. A directory that already holds a checkpoint is never
    overwritten: starting a new run there raises ``FileExistsError`` (pass ``resume=``
    to continue it).
    """
    resume = cfg.get("resume")
    run_dir = pathlib.Path(resume or cfg.get("run_dir") or default_run_dir(cfg))
    state = load_checkpoint(run_dir, cfg) if resume else None
    if state is None and (run_dir / "checkpoint.pt").exists():
        raise FileExistsError(
            f"{run_dir} already holds a run; pass resume={run_dir} to continue it or choose another run_dir"
        )
    return run_dir, state


def start_run_dir(run_dir: pathlib.Path, cfg: dict) -> None:
    """Creates the run directory and writes its ``config.json``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / "config.json", cfg)


class Progress:
    """A tqdm bar over frames (``progress=true``) or, without it, one log line an iteration."""

    def __init__(self, cfg: dict, frames_done: int, postfix: dict[str, str]):
        self.postfix = postfix  # bar label -> metrics key
        self.total = cfg["total_frames"]
        self.bar = None
        if cfg.get("progress", True):
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=frames_done, unit="frames", dynamic_ncols=True)

    def update(self, row: dict, frames: int) -> None:
        if self.bar is not None:
            self.bar.update(frames)
            self.bar.set_postfix({label: f"{row[key]:.2f}" for label, key in self.postfix.items()}, refresh=False)
        else:
            import logging

            logging.getLogger("elsllm_rl.training").info(
                "frames %d/%d fps %.0f %s", row["frames"], self.total, row["fps"],
                " ".join(f"{label} {row[key]:.3f}" for label, key in self.postfix.items()),
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
