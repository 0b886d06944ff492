"""Sample efficiency: the frames a run needs before its return reaches a level, and the area
under its return curve."""
from __future__ import annotations

import numpy as np

__all__ = ["frames_to_return", "late_rise", "return_auc"]


def frames_to_return(metrics: dict[str, np.ndarray], threshold: float, window: int = 20480) -> float | None:
    """The first frame count at which the mean return over a trailing window reaches ``threshold``.

    The trailing mean at iteration ``i`` averages the returns of the episodes that ended
    in the last ``window`` frames (rows weighted by their ``episodes`` count), the same
    window as the final figure of ``summary.json``. Only iterations whose window lies
    wholly inside the run count (``frames >= window``), so that a lucky first episode does
    not count as reaching the level.

    Args:
        metrics: columns of a ``metrics.csv`` (:func:`~elsllm_rl.evaluation.read_metrics`).
        threshold: the return to reach.
        window: the trailing window in environment frames.

    Returns:
        The ``frames`` value of the first such iteration, or ``None`` if the run never
        gets there.

    Examples:
        >>> import numpy as np
        >>> m = {"frames": np.array([1000.0, 2000, 3000, 4000]),
        ...      "episode_return": np.array([0.0, np.nan, 0.9, 0.95]),
        ...      "episodes": np.array([4.0, 0, 2, 2])}
        >>> frames_to_return(m, 0.8, window=1500)
        3000.0
        >>> frames_to_return(m, 0.8, window=2500)  # at 3000: 1.8 / 6 episodes; at 4000: 3.7 / 4
        4000.0
        >>> frames_to_return(m, 0.8, window=10000) is None
        True
    """
    frames = np.asarray(metrics["frames"], dtype=float)
    episodes = np.asarray(metrics["episodes"], dtype=float)
    returns = np.nan_to_num(np.asarray(metrics["episode_return"], dtype=float)) * (episodes > 0)
    # cumulative sums with a leading zero: window sums are differences of two entries
    weighted = np.concatenate([[0.0], np.cumsum(returns * episodes)])
    counts = np.concatenate([[0.0], np.cumsum(episodes)])
    start = np.searchsorted(frames, frames - window, side="right")  # first row inside each window
    end = np.arange(1, len(frames) + 1)
    n = counts[end] - counts[start]
    mean = np.divide(weighted[end] - weighted[start], n, out=np.zeros_like(n), where=n > 0)
    hits = np.flatnonzero((frames >= window) & (n > 0) & (mean >= threshold))
    return float(frames[hits[0]]) if hits.size else None


def return_auc(metrics: dict[str, np.ndarray], total_frames: int | None = None) -> float:
    """The normalised area under a run's return curve: its frame-weighted mean return.

    The curve is the mean return of the episodes that ended in each iteration, held
    from the previous iteration where none ended (0 before the first), as a step function
    of the frames; its area is divided by the frames covered, so a run that returns 1
    from the first frame scores 1 and one that never succeeds 0 (on MiniGrid's [0, 1]
    returns). The tuning sweep ranks configurations by it: it rewards learning early and
    staying there, where the final return alone cannot tell a fast learner from a slow one.

    Args:
        metrics: columns of a ``metrics.csv`` (:func:`~elsllm_rl.evaluation.read_metrics`).
        total_frames: the budget the area is taken over (default: the run's last frame
            count); a run that stopped short is counted up to where it stopped.

    Examples:
        >>> import numpy as np
        >>> m = {"frames": np.array([1000.0, 2000, 3000, 4000]),
        ...      "episode_return": np.array([0.0, np.nan, 1.0, 1.0]),
        ...      "episodes": np.array([4.0, 0, 2, 2])}
        >>> return_auc(m)  # 0 for the first 2000 frames, 1 for the last 2000
        0.5
    """
    frames = np.asarray(metrics["frames"], dtype=float)
    episodes = np.asarray(metrics["episodes"], dtype=float)
    returns = np.asarray(metrics["episode_return"], dtype=float)
    if frames.size == 0:
        return float("nan")
    held = np.empty_like(returns)
    last = 0.0
    for i, (r, n) in enumerate(zip(returns, episodes, strict=True)):
        if n > 0 and r == r:
            last = r
        held[i] = last
    widths = np.diff(np.concatenate([[0.0], frames]))
    end = float(frames[-1] if total_frames is None else min(total_frames, frames[-1]))
    keep = frames <= end
    return float((held[keep] * widths[keep]).sum() / max(end, 1.0))


def late_rise(metrics: dict[str, np.ndarray], fraction: float = 0.2) -> float:
    """How much a run's return still rose at its end: the mean return of the episodes that
    ended in the last ``fraction`` of its frames minus that of the ``fraction`` before
    (rows weighted by their ``episodes`` count); NaN where either part has no episode.

    Examples:
        >>> import numpy as np
        >>> m = {"frames": np.arange(1.0, 11.0) * 100, "episode_return": np.linspace(0.0, 0.9, 10),
        ...      "episodes": np.ones(10)}
        >>> round(late_rise(m), 2)  # the last two rows (0.8, 0.9) against the two before (0.6, 0.7)
        0.2
    """
    frames = np.asarray(metrics["frames"], dtype=float)
    returns = np.asarray(metrics["episode_return"], dtype=float)
    weights = np.asarray(metrics.get("episodes", np.ones_like(frames)), dtype=float)
    weights = np.where(np.isnan(returns), 0.0, weights)
    end = frames.max()
    late = frames > end * (1 - fraction)
    before = (frames > end * (1 - 2 * fraction)) & ~late

    def mean(mask):
        w = weights[mask]
        return float(np.nansum(returns[mask] * w) / w.sum()) if w.sum() > 0 else float("nan")

    return mean(late) - mean(before)
