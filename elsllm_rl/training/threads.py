"""The cores this process may run on (they size a local Ray instance too), and how many
torch threads a training process takes when its config leaves ``threads`` null."""
from __future__ import annotations

import os

__all__ = ["available_cores", "default_threads"]


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS reports one).

    Examples:
        >>> available_cores() >= 1
        True
    """
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def default_threads(workers: int = 1) -> int:
    """Torch threads for a process whose config says ``threads: null``.

    ``OMP_NUM_THREADS``, where it is set to a positive integer, wins: it is how a cluster
    scheduler, a test runner or a user running several jobs side by side caps each
    process. Otherwise the process gets the cores that its ``workers`` collector
    processes leave, at least one.

    Args:
        workers: collector worker processes beside this one (1: the envs step here).

    Raises:
        ValueError: ``workers`` is not positive.

    Examples:
        >>> import os
        >>> old = os.environ.pop("OMP_NUM_THREADS", None)
        >>> default_threads(workers=10**6)
        1
        >>> os.environ["OMP_NUM_THREADS"] = "3"
        >>> default_threads()
        3
        >>> _ = os.environ.pop("OMP_NUM_THREADS") if old is None else os.environ.update(OMP_NUM_THREADS=old)
    """
    if workers < 1:
        raise ValueError(f"workers must be positive, got {workers}")
    value = os.environ.get("OMP_NUM_THREADS", "").strip()
    if value.isdigit() and int(value) > 0:
        return int(value)
    return max(1, available_cores() // workers)
