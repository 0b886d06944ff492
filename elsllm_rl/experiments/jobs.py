"""The one job pool: training runs as ``python -m elsllm_rl.training`` processes, N at a time.

Every experiment (a study grid, the tuning sweep, the paper's experiments) becomes a list
of :class:`Job`: a run directory and the overrides that define its run. A job whose run has
a checkpoint resumes from it; one finished already is never made a job (the callers skip
runs finished in their run directories or committed under their results).
"""
from __future__ import annotations

import concurrent.futures
import pathlib
import subprocess
import sys
from dataclasses import dataclass

from elsllm_rl.run import RunDir
from elsllm_rl.training.threads import available_cores

__all__ = ["Job", "run_jobs", "threads_per_job"]


def threads_per_job(jobs: int) -> list[str]:
    """The ``threads=`` override of each run when ``jobs`` share the cores (none for one job).

    Examples:
        >>> threads_per_job(1)
        []
    """
    return [f"threads={max(1, available_cores() // jobs)}"] if jobs > 1 else []


@dataclass(frozen=True)
class Job:
    """One training run to do.

    Attributes:
        run: its run directory.
        overrides: the ``key=value`` overrides of its config (agent, env, seed, frames, ...).
    """

    run: RunDir
    overrides: tuple[str, ...]

    def arguments(self) -> list[str]:
        """Its train overrides: a new run in its directory, or the resumption of its checkpoint."""
        where = f"resume={self.run.path}" if self.run.has_checkpoint() else f"run_dir={self.run.path}"
        return [*self.overrides, where, "progress=false"]

    def command(self) -> list[str]:
        """The process that trains it."""
        return [sys.executable, "-m", "elsllm_rl.training", *self.arguments()]


def _say(line: str) -> None:
    """Prints one line in one write: print() writes the text and its newline apart, so the
    pool's threads ran their lines together."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _run_in_process(job: Job, tag: str) -> int:
    from elsllm_rl.training.cli import main

    _say(f"[{tag}] in process: " + " ".join(job.arguments()))
    code = main(job.arguments())
    _say(f"[{tag}] {'finished' if code == 0 else f'FAILED (exit code {code})'}: {job.run.path}")
    return code


def _run_one(job: Job, tag: str, to_log: bool) -> int:
    cmd = job.command()
    _say(f"[{tag}] " + " ".join(cmd))
    job.run.path.mkdir(parents=True, exist_ok=True)
    with open(job.run.path / "study.log", "a") as log:
        out = {"stdout": log, "stderr": subprocess.STDOUT} if to_log else {}
        code = subprocess.call(cmd, **out)
    _say(f"[{tag}] {'finished' if code == 0 else f'FAILED (exit code {code})'}: {job.run.path}")
    return code


def run_jobs(jobs: list[Job], parallel: int, tag: str = "study", in_process: bool = False) -> int:
    """Runs ``jobs`` in order, ``parallel`` at a time (give each ``threads_per_job(parallel)``).

    One at a time, a job prints to the terminal and the first failure stops the rest;
    several at a time, each logs to ``study.log`` in its run directory and the others go
    on. Returns the largest exit code. ``in_process`` (one at a time) trains in this
    process instead of a new one per job: no interpreter start per run, for short runs
    (the smoke budget); a run then sets this process's torch threads and seed.

    Raises:
        ValueError: ``parallel`` below 1, or above 1 in process.
    """
    if parallel < 1:
        raise ValueError(f"--jobs must be at least 1, got {parallel}")
    if in_process and parallel != 1:
        raise ValueError("in-process jobs run one at a time")
    if parallel == 1:
        for job in jobs:
            if code := (_run_in_process(job, tag) if in_process else _run_one(job, tag, to_log=False)):
                return code
        return 0
    with concurrent.futures.ThreadPoolExecutor(parallel) as pool:
        codes = list(pool.map(lambda job: _run_one(job, tag, to_log=True), jobs))
    return max(codes, default=0)


def finished_in(frames: int, *runs: RunDir | pathlib.Path | None) -> bool:
    """Whether any of ``runs`` (a run directory, or its committed copy) has finished ``frames`` frames."""
    return any(r is not None and RunDir(getattr(r, "path", r)).is_finished(frames) for r in runs)
