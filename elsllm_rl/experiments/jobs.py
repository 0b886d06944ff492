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

from elsllm_rl.run import RunDir, load_config
from elsllm_rl.run.config import config_differences
from elsllm_rl.training.threads import available_cores

__all__ = ["Job", "finished_in", "run_jobs", "set_aside", "settled", "threads_per_job"]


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

    @classmethod
    def of_grid(cls, root: str | pathlib.Path, agent: str, env: str, seed: int, total_frames: int,
                overrides: list[str] = (), parallel: int = 1) -> Job:
        """The job of one cell of a grid: ``root/<agent>_<env>_s<seed>`` (the run's own
        overrides first, then the experiment's; each run gets its share of the cores)."""
        return cls(RunDir.named(root, agent, env, seed),
                   (f"agent={agent}", f"env={env}", f"seed={seed}", f"total_frames={total_frames}",
                    *threads_per_job(parallel), *overrides))

    def arguments(self) -> list[str]:
        """Its train overrides: a new run in its directory, or the resumption of its checkpoint."""
        where = f"resume={self.run.path}" if self.run.has_checkpoint() else f"run_dir={self.run.path}"
        return [*self.overrides, where, "progress=false"]

    def describe(self, note: str = "") -> str:
        """What starting it does, for a plan's listing: ``start <dir>``, or ``resume <dir> (from
        about N frames)`` where its directory holds a checkpoint (a run cut off, or one finished
        at fewer frames than the plan now gives its cell); ``note`` joins the parentheses.

        Examples:
            >>> import tempfile
            >>> job = Job.of_grid(tempfile.mkdtemp(), "ppo", "Unlock", 0, 1000)
            >>> job.describe().startswith("start ") and job.describe().endswith("ppo_Unlock_s0")
            True
        """
        resume = self.run.has_checkpoint()
        notes = [f"from about {self.run.frames_done():,} frames"] * resume + [note] * bool(note)
        return f"{'resume' if resume else 'start'} {self.run.path}" + (f" ({'; '.join(notes)})" if notes else "")

    def command(self) -> list[str]:
        """The process that trains it."""
        return [sys.executable, "-m", "elsllm_rl.training", *self.arguments()]


def set_aside(run: RunDir) -> pathlib.Path | None:
    """Moves a stale run directory to ``<name>.stale`` (``.stale2``, ...) so that its run can
    start again there; nothing it holds is lost. Returns where it went (``None``: no directory)."""
    if not run.path.exists():
        return None
    target, n = run.path.with_name(run.path.name + ".stale"), 1
    while target.exists():
        n += 1
        target = run.path.with_name(f"{run.path.name}.stale{n}")
    run.path.rename(target)
    return target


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


def settled(frames: int, overrides: list[str], *runs: RunDir | pathlib.Path | None) -> tuple[bool, dict]:
    """Whether one of ``runs`` has finished ``frames`` frames *with the configuration the
    ``overrides`` make today*; and, when a finished one was made with another, what differs
    (``{key: (its value, today's)}``: a stale run, to be run again).

    A run finished under settings that have since changed (a new sweep choice, a per-task
    value that no longer reaches a tuned agent) does not count as done: its result is not
    what the experiment now asks for. A finished run without a ``config.json`` (files from
    before runs kept one) cannot be checked and counts as done.
    """
    finished = [RunDir(getattr(r, "path", r)) for r in runs if r is not None and finished_in(frames, r)]
    if not finished:
        return False, {}
    try:
        today = load_config(list(overrides))
    except (ValueError, FileNotFoundError):  # the job's own overrides are bad: it runs, and fails saying why
        return False, {}
    diff = {}
    for run in finished:
        if not (run.path / RunDir.CONFIG).is_file():
            return True, {}
        diff = config_differences(run.read_config(), today)
        if not diff:
            return True, {}
    return False, diff
