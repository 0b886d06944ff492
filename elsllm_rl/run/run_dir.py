"""A run directory: the one home of a run's files and of the rules about them.

``config.json`` (the resolved configuration, written when the run starts), ``checkpoint.pt``
(written atomically every ``checkpoint_every`` iterations and at the end), ``metrics.csv``
(one row per iteration), ``summary.json`` (the paper's final-window figures, written when
the run ends) and ``curves.png``. The training loops, evaluation and the experiment runner
all go through :class:`RunDir`; its default name is built by :func:`run_name` alone.
"""
from __future__ import annotations

import json
import logging
import pathlib

import numpy as np
import torch

from elsllm_rl.run.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint, write_json
from elsllm_rl.run.episodes import EpisodeLog
from elsllm_rl.run.loggers import Progress, close_loggers, extra_loggers, log_row
from elsllm_rl.run.metrics import MetricsWriter, read_metrics

__all__ = ["DEFAULT_ROOT", "RunDir", "RunRecorder", "path_safe", "run_name"]

logger = logging.getLogger(__name__)

#: where runs go when the config names no directory
DEFAULT_ROOT = pathlib.Path("runs")


def path_safe(env: str) -> str:
    """An env id as a file name's part (``procgen:maze`` -> ``procgen-maze``)."""
    return str(env).replace("/", "-").replace(":", "-")


def run_name(agent: str, env: str, seed: int) -> str:
    """A run directory's default name, ``<agent>_<env>_s<seed>`` with the env id made path-safe.

    Examples:
        >>> run_name("elsllm", "procgen:maze", 2)
        'elsllm_procgen-maze_s2'
    """
    return f"{agent}_{path_safe(env)}_s{seed}"


class RunDir:
    """The files of one training run.

    Args:
        path: the directory (it need not exist yet).

    Examples:
        >>> import tempfile
        >>> run = RunDir.named(tempfile.mkdtemp(), "ppo", "Unlock", 0)
        >>> run.path.name, run.is_finished(1000), run.summary() is None
        ('ppo_Unlock_s0', False, True)
    """

    CONFIG = "config.json"
    METRICS = "metrics.csv"
    SUMMARY = "summary.json"
    CURVES = "curves.png"

    def __init__(self, path: str | pathlib.Path):
        self.path = pathlib.Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @classmethod
    def named(cls, root: str | pathlib.Path, agent: str, env: str, seed: int) -> RunDir:
        """``root/<agent>_<env>_s<seed>``."""
        return cls(pathlib.Path(root) / run_name(agent, env, seed))

    @classmethod
    def of(cls, cfg: dict) -> RunDir:
        """The directory a config names: ``resume``, else ``run_dir``, else ``runs/<name>``."""
        path = cfg.get("resume") or cfg.get("run_dir")
        return cls(path) if path else cls.named(DEFAULT_ROOT, cfg["agent"], cfg["env"], cfg["seed"])

    # ------------------------------------------------------------------ reading
    @property
    def checkpoint_path(self) -> pathlib.Path:
        return self.path / CHECKPOINT_NAME

    @property
    def metrics_path(self) -> pathlib.Path:
        return self.path / self.METRICS

    def has_checkpoint(self) -> bool:
        return self.checkpoint_path.is_file()

    def read_config(self) -> dict:
        """The run's ``config.json``.

        Raises:
            FileNotFoundError: the directory holds no ``config.json``.
        """
        path = self.path / self.CONFIG
        if not path.is_file():
            raise FileNotFoundError(f"{str(self.path)!r} holds no {self.CONFIG}: not a run directory")
        return json.loads(path.read_text())

    def summary(self) -> dict | None:
        """The run's ``summary.json``, ``None`` before it has finished once."""
        path = self.path / self.SUMMARY
        return json.loads(path.read_text()) if path.is_file() else None

    def torch_threads(self) -> int | None:
        """The torch threads the run trained with: its summary's ``torch_threads`` (written by
        :meth:`finish`), else its config's ``threads``; ``None`` where neither says
        (``threads: null``: its machine's cores, or ``OMP_NUM_THREADS``).

        Examples:
            >>> import json, tempfile
            >>> run = RunDir(tempfile.mkdtemp())
            >>> _ = (run.path / "config.json").write_text(json.dumps({"threads": None}))
            >>> run.torch_threads() is None
            True
            >>> _ = (run.path / "summary.json").write_text(json.dumps({"torch_threads": 2}))
            >>> run.torch_threads()
            2
        """
        recorded = (self.summary() or {}).get("torch_threads")
        if recorded is None and (self.path / self.CONFIG).is_file():
            recorded = self.read_config().get("threads")
        return None if recorded is None else int(recorded)

    def is_finished(self, frames: int) -> bool:
        """Whether the run has a summary covering at least ``frames`` frames."""
        summary = self.summary()
        return summary is not None and summary.get("frames", 0) >= frames

    def finished_as_configured(self) -> bool:
        """Whether its summary covers the frames its ``config.json`` asks for: ``False`` before
        a first finish, and while a run resumed to more frames is under way (its summary is
        still the earlier finish's, its metrics and config the new run's). A run without a
        config, or a summary without frames (older files), counts by its summary alone.

        Examples:
            >>> import json, tempfile
            >>> run = RunDir(tempfile.mkdtemp())
            >>> _ = (run.path / "summary.json").write_text(json.dumps({"frames": 2048}))
            >>> _ = (run.path / "config.json").write_text(json.dumps({"total_frames": 4096}))
            >>> run.finished_as_configured()
            False
        """
        summary = self.summary()
        if summary is None:
            return False
        if "frames" not in summary or not (self.path / self.CONFIG).is_file():
            return True
        return summary["frames"] >= int(self.read_config().get("total_frames") or 0)

    def frames_done(self) -> int:
        """About how many frames a resumption of this run starts from: the frames of the last
        iteration in its ``metrics.csv`` where it holds a checkpoint (the checkpoint is at most
        ``checkpoint_every`` iterations behind it); 0 without a checkpoint, or before its first
        iteration. Cheap: the checkpoint (a DTQN's holds its replay buffer) is not read.

        Examples:
            >>> import tempfile
            >>> RunDir(tempfile.mkdtemp()).frames_done()
            0
        """
        if not self.has_checkpoint() or not self.metrics_path.is_file():
            return 0
        try:
            frames = read_metrics(self.path).get("frames")
        except ValueError:  # no rows yet
            return 0
        return 0 if frames is None else int(np.nanmax(frames))

    def load_checkpoint(self, cfg: dict | None = None) -> dict:
        """The checkpoint's state (see :func:`~elsllm_rl.run.checkpoint.load_checkpoint`)."""
        return load_checkpoint(self.path, cfg)

    # ------------------------------------------------------------------ a run's life
    def prepare(self, cfg: dict) -> dict | None:
        """Before training: the checkpoint to continue from (``resume=``), or ``None``.

        Reads only: nothing is written until :meth:`start`, which a loop calls once its
        env and networks are built, so a run that fails to start leaves an existing
        directory as it was.

        Raises:
            FileExistsError: a new run asked for a directory that holds a checkpoint
                (pass ``resume=`` to continue it).
        """
        if cfg.get("resume"):
            return self.load_checkpoint(cfg)
        if self.has_checkpoint():
            raise FileExistsError(
                f"{self.path} already holds a run; pass resume={self.path} to continue it or choose another run_dir"
            )
        return None

    def start(self, cfg: dict) -> None:
        """Creates the directory and writes ``config.json``."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_json(self.path / self.CONFIG, cfg)

    def recorder(self, cfg: dict, frames_done: int, resumed_iteration: int | None, postfix: dict[str, str]):
        """What records the run's iterations (:class:`RunRecorder`)."""
        return RunRecorder(self, cfg, frames_done, resumed_iteration, postfix)

    def save_checkpoint(self, state: dict) -> pathlib.Path:
        """Writes the checkpoint atomically (with the RNG states)."""
        return save_checkpoint(self.path, state)

    def finish(self, cfg: dict, frames: int, episodes: EpisodeLog, extra: dict | None = None) -> dict:
        """Writes ``summary.json`` (the final-window figures, then ``extra``'s) and
        ``curves.png``; returns the summary.

        The summary also records ``torch_threads``, the torch thread count of the process that
        finished the run: floating-point sums run in a different order at another count, so a
        seed repeats its run exactly only at the same count (and torch build and CPU)."""
        summary = {
            "agent": cfg["agent"],
            "env": cfg["env"],
            "seed": cfg["seed"],
            "frames": frames,
            "final_window": cfg["final_window"],
            **episodes.final(frames, cfg["final_window"]),
            **(extra or {}),
            "torch_threads": torch.get_num_threads(),
            "run_dir": str(self.path),
        }
        write_json(self.path / self.SUMMARY, summary)
        try:
            from elsllm_rl.run.curves import plot_runs

            summary["curves"] = str(plot_runs([self.path], self.path / self.CURVES,
                                              title=f"{cfg['agent']} on {cfg['env']}"))
        except (ValueError, FileNotFoundError) as err:  # no rows yet
            logger.warning("no curves: %s", err)
        return summary


class RunRecorder:
    """Records a training run's iterations: ``metrics.csv``, the extra loggers and the progress bar.

    Args:
        run: the run directory.
        cfg: the run's config (``loggers``, ``total_frames``, ``progress``).
        frames_done: frames trained before (a resumed run).
        resumed_iteration: the checkpoint's iteration when resuming (its later rows are
            dropped from ``metrics.csv``), ``None`` for a new run.
        postfix: bar label -> metrics key shown beside the bar.
    """

    def __init__(self, run: RunDir, cfg: dict, frames_done: int, resumed_iteration: int | None,
                 postfix: dict[str, str]):
        self.metrics = MetricsWriter(run.metrics_path, resumed_iteration)
        self.loggers = extra_loggers(cfg.get("loggers") or [], run.path)
        self.progress = Progress(cfg["total_frames"], frames_done, postfix, bar=cfg.get("progress", True))

    def write(self, row: dict, frames: int) -> None:
        """One iteration's row, which collected ``frames`` frames."""
        self.metrics.write(row)
        log_row(self.loggers, row, row["frames"])
        self.progress.update(row, frames)

    def close(self) -> None:
        self.progress.close()
        self.metrics.close()
        close_loggers(self.loggers)
