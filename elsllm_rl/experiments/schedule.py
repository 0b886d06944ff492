"""Which of a plan's runs fit in a time limit: a machine held for a few hours (a cluster job's
wall-clock limit, a lent machine whose disk goes with it) should start only the runs that will
finish there, since a run cut off mid-way is lost wherever its directory does not survive."""
from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["Fit", "fit_in_hours"]

T = TypeVar("T")


@dataclass(frozen=True)
class Fit:
    """What :func:`fit_in_hours` keeps and leaves.

    Attributes:
        kept: the runs to start, in order.
        left: the runs left for a later call, in order.
        ends: each kept run's expected end, in hours from the start.
    """

    kept: list
    left: list
    ends: list[float]


def fit_in_hours(runs: Sequence[T], seconds: Callable[[T], float], parallel: int, hours: float) -> Fit:
    """The runs, in order, that ``parallel`` lanes finish within ``hours`` by the clock ``seconds``.

    The lanes are simulated as the job pool runs them (each run goes to the lane that frees
    first, in the runs' order); a run that would end after the limit is left for a later
    call and the next ones are tried in its place, so a long run does not hold back shorter
    ones behind it.

    Args:
        runs: the runs still to do, in the order the plan gives them.
        seconds: a run's expected seconds (the dry run's clock, :class:`~elsllm_rl.experiments.plan.RunClock`).
        parallel: the runs at a time (``--jobs``).
        hours: the time limit.

    Returns:
        The runs to start, those left for later, and each kept run's expected end.

    Raises:
        ValueError: ``hours`` not above 0, or ``parallel`` below 1.

    Examples:
        >>> fit = fit_in_hours(["a", "b", "c", "d"], {"a": 3600, "b": 7200, "c": 1800, "d": 600}.get, 2, 1.5)
        >>> fit.kept, fit.left, fit.ends
        (['a', 'c', 'd'], ['b'], [1.0, 0.5, 0.6666666666666666])
    """
    if not hours > 0:
        raise ValueError(f"the time limit must be above 0 hours, got {hours}")
    if parallel < 1:
        raise ValueError(f"--jobs must be at least 1, got {parallel}")
    limit = hours * 3600
    lanes = [0.0] * parallel  # when each lane frees, in seconds from the start
    kept, left, ends = [], [], []
    for run in runs:
        start = lanes[0]
        end = start + seconds(run)
        if end > limit:
            left.append(run)
            continue
        heapq.heapreplace(lanes, end)
        kept.append(run)
        ends.append(end / 3600)
    return Fit(kept, left, ends)
