"""The verdict rules: how the numbers of the runs become *ahead*, *behind*, *level*, and
*holds*, *does not hold* or *inconclusive at this budget* for each claim of the paper.

Every rule is a named function here; the report (:mod:`elsllm_rl.experiments.report`)
lays out their evidence and calls them.
"""
from __future__ import annotations

import math
import statistics

from elsllm_rl.analysis.statistics import bootstrap_difference

__all__ = [
    "DECIDED", "INCONCLUSIVE", "MIN_SEEDS", "PRACTICAL_MARGIN", "against_paper", "all_ahead", "best_or_on_par",
    "compare", "helm_inferior", "long_tasks_unconverged", "lowest_first", "mixed_against",
]

#: the smallest difference of mean final returns read as ahead or behind: on MiniGrid's
#: 0-1 return (1 - 0.9 steps / max_steps) about 3 steps of episode length, which is what
#: separates agents that all solve a task; a bootstrap over 3 seeds is narrow, and without
#: a floor it calls such ceiling differences "ahead". One margin for every experiment: on
#: Procgen's 0-10 returns it is negligible, so those comparisons rest on the interval alone
PRACTICAL_MARGIN = 0.01
#: the fewest seeds per agent a comparison (or Table 1's interval) is read from
MIN_SEEDS = 3
#: the verdicts of `compare` that decide a comparison; "too few seeds" and "no episode ended" do not
DECIDED = ("ahead", "behind", "level")
INCONCLUSIVE = "inconclusive at this budget"


def compare(a: list[float], b: list[float], seed: int = 0,
            margin: float = PRACTICAL_MARGIN) -> tuple[str, float, float, float]:
    """``a`` against ``b`` (final returns over seeds): ahead or behind when the 95% bootstrap
    interval of the difference of the means excludes 0 and the difference is at least
    ``margin``, level otherwise; and (difference, low, high).

    Examples:
        >>> compare([0.9, 0.92, 0.91], [0.5, 0.52, 0.51])[0], compare([0.9], [0.5])[0]
        ('ahead', 'too few seeds')
    """
    a, b = [x for x in a if not math.isnan(x)], [x for x in b if not math.isnan(x)]
    if not a or not b:
        return "no episode ended", math.nan, math.nan, math.nan
    if len(a) < MIN_SEEDS or len(b) < MIN_SEEDS:
        diff = (statistics.mean(a) - statistics.mean(b)) if a and b else math.nan
        return "too few seeds", diff, math.nan, math.nan
    diff, low, high = bootstrap_difference(a, b, seed=seed)
    verdict = "ahead" if low > 0 and diff >= margin else "behind" if high < 0 and diff <= -margin else "level"
    return verdict, diff, low, high


def all_ahead(got: list[str]) -> str:
    """A claim that ELSLLM is ahead in every one of these comparisons.

    Examples:
        >>> all_ahead(["ahead", "ahead"]), all_ahead(["ahead", "behind"]), all_ahead(["ahead", "level"])
        ('holds', 'does not hold', 'inconclusive at this budget')
    """
    if not got or "not run" in got:
        return f"{INCONCLUSIVE} (not run)"
    if all(x == "ahead" for x in got):
        return "holds"
    return "does not hold" if "behind" in got else INCONCLUSIVE


def best_or_on_par(verdicts: dict[str, dict[str, str]], envs: list[str], baselines: list[str]) -> tuple[str, list[str]]:
    """Figure 6: ELSLLM best or on par with the strongest baseline on every task.

    ``verdicts[env][baseline]`` is :func:`compare`'s word for ELSLLM against it. Holds when
    ELSLLM is ahead of or level with every baseline on every task; does not hold when it is
    behind one on a task where every comparison is decided. Returns the verdict and the
    tasks where it is behind.
    """
    ran = [e for e in envs if all(verdicts[e][o] in DECIDED for o in baselines)]
    behind = [e for e in ran if any(verdicts[e][o] == "behind" for o in baselines)]
    on_par = [e for e in ran if all(verdicts[e][o] in ("ahead", "level") for o in baselines)]
    partial = f" ({len(ran)} of {len(envs)} tasks run)" if len(ran) < len(envs) else ""
    some = any(verdicts[e][o] != "not run" for e in envs for o in baselines)
    if not ran:
        return f"{INCONCLUSIVE} (" + ("no task has enough seeds of every agent yet" if some else "not run") + ")", []
    if behind:
        return "does not hold", behind
    return ("holds" if len(on_par) == len(envs) else INCONCLUSIVE + partial), behind


def helm_inferior(helm_verdicts: list[str], tasks: int) -> str:
    """Figure 6: HELM significantly inferior to ELSLLM (ELSLLM ahead of HELM on every task).

    ``helm_verdicts``: the decided comparisons so far. Behind anywhere, or level on most of
    the ``tasks``, decides it before every task has run.
    """
    if not helm_verdicts:
        return f"{INCONCLUSIVE} (not run)"
    if any(x == "behind" for x in helm_verdicts) or helm_verdicts.count("level") > tasks / 2:
        return "does not hold"
    if len(helm_verdicts) == tasks and all(x == "ahead" for x in helm_verdicts):
        return "holds"
    return INCONCLUSIVE + (f" ({len(helm_verdicts)} of {tasks} tasks run)" if len(helm_verdicts) < tasks else "")


def mixed_against(got: list[str], tasks: int) -> str:
    """Figure 6: LSTM-PPO mixed against PPO (ahead on some tasks, behind on others).

    Does not hold when every task is decided the same way (all ahead, or all behind).
    """
    if not got:
        return INCONCLUSIVE
    if "ahead" in got and "behind" in got:
        return "holds"
    if len(got) == tasks and len(set(got)) == 1 and got[0] != "level":
        return "does not hold"
    return INCONCLUSIVE


def against_paper(mean: float, low: float, high: float, paper: float, lower_is_better: bool = False) -> str:
    """Where this project's number stands against the paper's: its 95% interval above, below
    or around the paper's mean (the paper's own spread is not used: it gives no intervals).

    Examples:
        >>> against_paper(0.5, 0.4, 0.6, 0.94), against_paper(0.3, 0.1, 0.5, 0.31)
        ('below (worse)', 'level')
    """
    if math.isnan(mean):
        return "no episode ended"
    side = "above" if low > paper else "below" if high < paper else "level"
    if side != "level":
        better = (side == "below") == lower_is_better
        side += " (better)" if better else " (worse)"
    return side


def long_tasks_unconverged(means: dict[str, float], long_tasks: list[str]) -> str:
    """Table 1: DTQN does not converge (final return below 0.9) on the long tasks.

    ``means``: DTQN's mean final return on the tasks with enough seeds.
    """
    run = [e for e in long_tasks if e in means]
    if not run:
        return f"{INCONCLUSIVE} (not run)"
    if any(means[e] >= 0.9 for e in run):
        return "does not hold"
    if len(run) == len(long_tasks):
        return "holds"
    return f"{INCONCLUSIVE} ({len(run)} of {len(long_tasks)} of those tasks run)"


def lowest_first(errors: dict[str, float], agents: list[str], best: str) -> str:
    """Table 2: ``best``'s value error the lowest of ``agents``' (every one evaluated)."""
    if len(errors) < len(agents):
        return f"{INCONCLUSIVE} (not run)"
    return "holds" if min(errors, key=errors.get) == best else "does not hold"
