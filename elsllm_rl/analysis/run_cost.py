"""What a run cost: its training time from ``metrics.csv``, with pauses left out."""
from __future__ import annotations

from collections import Counter

import numpy as np

__all__ = ["STALL_FACTOR", "cpu_time_line", "training_seconds"]

#: an iteration's most seconds, in medians of its run's iterations (a pause counts as this)
STALL_FACTOR = 5.0


def training_seconds(metrics: dict[str, np.ndarray], stall_factor: float = STALL_FACTOR) -> float:
    """A run's collection and update time, each iteration counted at most ``stall_factor``
    times the run's median iteration.

    A run stopped mid-iteration (SIGSTOP while a check needs the cores, a suspended
    laptop) logs that iteration's wall time, pause included, in ``time_collect`` or
    ``time_update``; summed as they are, a 15-minute pause adds 15 minutes to a run of an
    hour. The cap leaves the run's ordinary iterations as they are (DTQN's fast prefill
    ones are below the median, not above) and counts a stalled one as a slow iteration.

    Args:
        metrics: columns of a ``metrics.csv`` (:func:`~elsllm_rl.evaluation.read_metrics`),
            with ``time_collect`` and ``time_update`` in seconds (empty cells count 0).
        stall_factor: an iteration's most seconds, in medians of the run's iterations.

    Returns:
        Seconds of training time.

    Raises:
        ValueError: ``stall_factor`` below 1, or no timing columns.

    Examples:
        >>> import numpy as np
        >>> m = {"time_collect": np.array([1.0, 1.0, 900.0, 1.0]),   # one iteration paused 15 min
        ...      "time_update": np.array([2.0, 2.0, 2.0, np.nan])}
        >>> training_seconds(m)  # 3 + 3 + 15 (5 x the median 3) + 1
        22.0
        >>> training_seconds(m, stall_factor=1000.0)
        909.0
    """
    if stall_factor < 1:
        raise ValueError(f"stall_factor must be at least 1, got {stall_factor}")
    if "time_collect" not in metrics and "time_update" not in metrics:
        raise ValueError("metrics have neither time_collect nor time_update: not a training run's metrics.csv")
    columns = [np.nan_to_num(np.asarray(metrics[k], dtype=float)) for k in ("time_collect", "time_update")
               if k in metrics]
    per_iteration = np.sum(columns, axis=0)
    if per_iteration.size == 0:
        return 0.0
    cap = stall_factor * float(np.median(per_iteration))
    return float(np.minimum(per_iteration, cap).sum())


def _threads_clause(threads: Counter | None) -> str:
    """How the runs were threaded: ``threads`` counts runs by their
    :meth:`~elsllm_rl.run.RunDir.torch_threads`."""
    if not threads:
        return "torch threads as each run's config set them"
    parts = []
    for k in sorted(threads, key=lambda t: (t is None, t or 0)):
        n = threads[k]
        runs = f"{n} run{'s' if n != 1 else ''}"
        if k is None:
            parts.append(f"{runs} at all of their machine's cores (`threads: null`)")
        elif k == 1:
            parts.append(f"{runs} at one torch thread")
        else:
            parts.append(f"{runs} at {k} torch threads")
    return ", ".join(parts)


def cpu_time_line(what: str, seconds: dict[str, float], threads: Counter | None = None) -> str:
    """One sentence: training hours per agent and in all (:func:`training_seconds` each), and
    how many runs trained at each torch thread count (``threads``, from
    :meth:`~elsllm_rl.run.RunDir.torch_threads`).

    The hours are each run's own time, as the dry run's CPU-hours are: a run at two threads
    held two cores for them.

    Examples:
        >>> line = cpu_time_line("CPU time", {"ppo": 3600.0}, Counter({1: 2, None: 1}))
        >>> line.endswith("ppo 1.0 h; total 1.0 CPU-hours.")
        True
        >>> "2 runs at one torch thread" in line and "1 run at all of their machine's cores" in line
        True
    """
    k = f"{STALL_FACTOR:g}x"
    return (f"{what} (their collection and update time; {_threads_clause(threads)}; "
            f"an iteration over {k} its run's median, such as a pause, counts at {k}): "
            + ", ".join(f"{a} {s / 3600:.1f} h" for a, s in seconds.items())
            + f"; total {sum(seconds.values()) / 3600:.1f} CPU-hours.")
