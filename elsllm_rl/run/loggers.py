"""What a run reports as it trains: TorchRL's extra loggers and the progress bar."""
from __future__ import annotations

import logging
import math
import pathlib
import time

__all__ = ["Progress", "close_loggers", "extra_loggers", "log_row"]

logger = logging.getLogger("elsllm_rl.training")


def extra_loggers(names: list[str], run_dir: pathlib.Path) -> list:
    """TorchRL loggers named in ``names`` (``tensorboard``, ``wandb``, ``csv``) writing under ``run_dir``.

    ``tensorboard`` writes event files to ``run_dir/<run name>/``; ``wandb`` logs to
    W&B under ``run_dir/wandb/`` and reads its usual variables (``WANDB_PROJECT``;
    ``WANDB_MODE=offline`` keeps the run on disk for a later ``wandb sync``).
    """
    loggers = []
    for name in names or []:
        from torchrl.record.loggers import get_logger

        loggers.append(get_logger(name, logger_name=str(run_dir), experiment_name=run_dir.name))
    return loggers


def close_loggers(loggers: list) -> None:
    """Flushes and closes the extra loggers (a W&B run is finished)."""
    for lg in loggers:
        lg.close()


def log_row(loggers: list, row: dict, frames: int) -> None:
    """Sends the numeric entries of a metrics row to the extra loggers."""
    for lg in loggers:
        for k, v in row.items():
            if isinstance(v, (int, float)) and not math.isnan(v):
                lg.log_scalar(k, v, step=frames)


class Progress:
    """A tqdm bar over frames (``progress=true``) or, without it, log lines: one an iteration,
    at most one every ``log_every_s`` seconds (a DTQN run stepping one frame an iteration
    would write one a frame), and always the last.

    Args:
        total: the run's frame budget.
        frames_done: frames already trained (a resumed run).
        postfix: bar label -> metrics key, shown beside the bar.
        bar: draw the bar (else log lines).
        log_every_s: the least time between two log lines.
    """

    def __init__(self, total: int, frames_done: int, postfix: dict[str, str], bar: bool = True,
                 log_every_s: float = 10.0):
        self.postfix = postfix
        self.total = total
        self.bar = None
        self.log_every_s = log_every_s
        self._last_log, self._last_frames = -math.inf, frames_done
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=frames_done, unit="frames", dynamic_ncols=True)

    def update(self, row: dict, frames: int) -> None:
        if self.bar is not None:
            self.bar.update(frames)
            self.bar.set_postfix({label: f"{row[key]:.2f}" for label, key in self.postfix.items()}, refresh=False)
        elif (now := time.monotonic()) - self._last_log >= self.log_every_s or row["frames"] >= self.total:
            # fps over the frames since the last line (the row's own when it is the first)
            fps = row["fps"] if self._last_log == -math.inf else (row["frames"] - self._last_frames) / (
                now - self._last_log)
            self._last_log, self._last_frames = now, row["frames"]
            logger.info(
                "frames %d/%d fps %.0f %s", row["frames"], self.total, fps,
                " ".join(f"{label} {row[key]:.3f}" for label, key in self.postfix.items()),
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
