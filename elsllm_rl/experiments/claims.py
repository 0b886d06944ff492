"""The verdict rules: how the numbers of the runs become *ahead*, *behind*, *level*, and
*holds*, *does not hold* or *inconclusive at this budget* for each claim of the paper.

Every rule is a named function here; the report (:mod:`elsllm_rl.experiments.report`)
lays out their evidence and calls them.
"""
from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, replace

from elsllm_rl.analysis.statistics import detectable_difference, holm, permutation_test

__all__ = [
    "ALPHA", "CLIMB_FRACTION", "DECIDED", "INCONCLUSIVE", "MIN_SEEDS", "PRACTICAL_MARGIN", "UNSETTLED", "Comparison",
    "against_paper", "all_ahead", "best_or_on_par", "climb_bound", "compare", "curves", "dtqn_reproduced",
    "helm_inferior", "in_family", "long_tasks_unconverged", "lowest_first", "mixed_against", "plateaued",
    "pretraining_helps", "seeds_for_family", "settled_together",
]

#: the smallest difference of mean final returns read as ahead or behind: on MiniGrid's
#: 0-1 return (1 - 0.9 steps / max_steps) about 3 steps of episode length, which is what
#: separates agents that all solve a task. One margin for every experiment: on Procgen's
#: 0-10 returns it is negligible, so those comparisons rest on the test alone
PRACTICAL_MARGIN = 0.01
#: the level of every test, and of each claim's family of tests (Holm)
ALPHA = 0.05
#: the fewest seeds per agent a comparison is read from (an exact permutation test of 3
#: against 3 can never go below p = 0.1; 5 against 5 reaches 0.008)
MIN_SEEDS = 5
#: the verdicts of `compare` that decide a comparison; "too few seeds", "still rising",
#: "fell late" and "no episode ended" do not
DECIDED = ("ahead", "behind", "level")
#: a seed whose mean return over its last 20% of frames is above the 20% before by more than
#: this fraction of the task's success threshold is still learning (it found the task's
#: sequence late), whatever its cell's other seeds do: 0.2 on MiniGrid's 0-1 return, ten times
#: the largest rise of a seed in the DoorKey-5x5 cells, where every run has plateaued; one that
#: falls by more (a policy that collapsed after solving) has not plateaued either
CLIMB_FRACTION = 0.25
INCONCLUSIVE = "inconclusive at this budget"
#: the verdict of `compare` on curves that have not plateaued, by the word of `curves`
UNSETTLED = {"rising": "still rising", "falling": "fell late"}


@dataclass(frozen=True)
class Comparison:
    """One agent's final returns against another's, by the project's rule (:func:`compare`).

    Attributes:
        verdict: ``ahead``, ``behind``, ``level``, ``too few seeds``, ``still rising``,
            ``fell late`` or ``no episode ended``.
        difference: mean of the first minus mean of the second.
        p: the permutation test's two-sided p (after Holm's adjustment once in a family).
        detectable: the difference the test finds 80% of the time at level ``ALPHA`` at
            these seeds and this spread (so *level* reads *level within ±detectable*).
        seeds: the two seed counts.
        frames: the frames of the runs (for *still rising at N frames*, *fell late at N frames*).
        spread: the pooled standard deviation of the seeds' returns.
        family: the comparisons of the claim it was read in (:func:`in_family`; 1 alone).
        needed: in a family, the seeds a side at which the exact test can reach Holm's
            strictest level (``ALPHA / family``); 0 alone.
    """

    verdict: str
    difference: float = math.nan
    p: float = math.nan
    detectable: float = math.nan
    seeds: tuple[int, int] = (0, 0)
    frames: int | None = None
    spread: float = math.nan
    family: int = 1
    needed: int = 0

    @property
    def decided(self) -> bool:
        return self.verdict in DECIDED


def _decide(difference: float, p: float, margin: float, alpha: float) -> str:
    if p < alpha and abs(difference) >= margin:
        return "ahead" if difference > 0 else "behind"
    return "level"


def compare(a: list[float], b: list[float], margin: float = PRACTICAL_MARGIN, alpha: float = ALPHA,
            curve: str = "plateaued", frames: int | None = None, min_seeds: int = MIN_SEEDS) -> Comparison:
    """``a`` against ``b`` (final returns over seeds): *ahead* or *behind* when an exact
    permutation test of the difference of means gives p below ``alpha`` and the difference is
    at least ``margin``; *level* otherwise. Read inside a claim, the p-values of its family
    of comparisons are adjusted together (:func:`in_family`). Not decided: fewer than
    ``min_seeds`` seeds on a side, or curves that have not plateaued (``curve``, the word of
    :func:`curves` for the two cells together: ``rising`` gives *still rising*, ``falling``
    *fell late*; no final-return verdict is drawn on a curve that has not settled).

    Why this test: it is exact under the null of two agents that learn alike whatever the
    shape of their returns (seeds that split between solving and failing make them bimodal,
    where a t-test's or a small-sample bootstrap's error rate is not what it says); its
    false-call rate is measured in ``tests/experiments/test_claims.py`` on simulated agents at
    the spreads of the committed runs.

    Examples:
        >>> compare([0.9, 0.92, 0.91, 0.93, 0.9], [0.5, 0.52, 0.51, 0.5, 0.53]).verdict
        'ahead'
        >>> compare([0.9, 0.92, 0.91], [0.5, 0.52, 0.51]).verdict
        'too few seeds'
    """
    a, b = [x for x in a if not math.isnan(x)], [x for x in b if not math.isnan(x)]
    if not a or not b:
        return Comparison("no episode ended", seeds=(len(a), len(b)), frames=frames)
    difference = statistics.mean(a) - statistics.mean(b)
    seeds = (len(a), len(b))
    if len(a) < min_seeds or len(b) < min_seeds:
        return Comparison("too few seeds", difference, seeds=seeds, frames=frames)
    spread = math.sqrt(((len(a) - 1) * _var(a) + (len(b) - 1) * _var(b)) / max(len(a) + len(b) - 2, 1))
    detectable = max(detectable_difference(spread, len(a), len(b), alpha), margin)
    if curve in UNSETTLED:
        return Comparison(UNSETTLED[curve], difference, seeds=seeds, detectable=detectable, frames=frames,
                          spread=spread)
    p = permutation_test(a, b)
    return Comparison(_decide(difference, p, margin, alpha), difference, p, detectable, seeds, frames, spread)


def _var(x: list[float]) -> float:
    return statistics.variance(x) if len(x) > 1 else 0.0


def seeds_for_family(size: int, alpha: float = ALPHA) -> int:
    """The fewest seeds a side (equal sides) at which the exact permutation test can reach
    ``alpha / size``, Holm's strictest level in a family of ``size`` comparisons: below it no
    comparison of the family can be called, however large the difference.

    Examples:
        >>> seeds_for_family(1), seeds_for_family(2), seeds_for_family(21), seeds_for_family(28)
        (4, 5, 6, 7)
    """
    n = 2
    while 2 / math.comb(2 * n, n) >= alpha / size:
        n += 1
    return n


def in_family(comparisons: dict, margin: float = PRACTICAL_MARGIN, alpha: float = ALPHA) -> dict:
    """The decided comparisons of one claim re-read with Holm-adjusted p-values, so that the
    chance of any false *ahead* or *behind* in the claim stays at ``alpha``; the others as
    they are.

    Each re-read comparison's ``detectable`` difference is the one found 80% of the time at
    Holm's strictest level, ``alpha`` over the family's size (what a call of the family needs
    first). A comparison whose seeds can never reach that level (5 against 5 in a family of
    21: the smallest p of 252 splits is 0.0079) is *too few seeds* rather than *level*, with
    the seeds it needs (``needed``).

    Examples:
        >>> six = {"seeds": (6, 6)}
        >>> fam = {"t1": Comparison("ahead", 0.2, 0.008, **six), "t2": Comparison("ahead", 0.1, 0.03, **six)}
        >>> {k: c.verdict for k, c in in_family(fam).items()}
        {'t1': 'ahead', 't2': 'ahead'}
        >>> in_family({**fam, "t3": Comparison("level", 0.0, 0.9, **six)})["t2"].verdict  # 0.03 x 2 > 0.05
        'level'
        >>> c = in_family({t: Comparison("ahead", 0.5, 0.008, seeds=(5, 5)) for t in range(21)})[0]
        >>> c.verdict, c.needed
        ('too few seeds', 6)
    """
    decided = {k: c for k, c in comparisons.items() if c.decided}
    size = len(decided)
    adjusted = holm({k: c.p for k, c in decided.items()})
    out = dict(comparisons)
    for key, c in decided.items():
        n_a, n_b = c.seeds
        if size > 1 and 2 / math.comb(n_a + n_b, n_a) >= alpha / size:
            out[key] = replace(c, verdict="too few seeds", p=adjusted[key], detectable=math.inf, family=size,
                               needed=seeds_for_family(size, alpha))
            continue
        detectable = c.detectable
        if size > 1 and not math.isnan(c.spread):
            detectable = max(detectable_difference(c.spread, n_a, n_b, alpha / size), margin)
        out[key] = replace(c, p=adjusted[key], verdict=_decide(c.difference, adjusted[key], margin, alpha),
                           detectable=detectable, family=size)
    return out


def climb_bound(threshold: float = 0.8) -> float:
    """The late rise of one seed past which its cell is still rising: :data:`CLIMB_FRACTION`
    of the task's success ``threshold`` (0.8 on MiniGrid, 5 on Procgen).

    Examples:
        >>> climb_bound(), climb_bound(5.0)
        (0.2, 1.25)
    """
    return CLIMB_FRACTION * threshold


def plateaued(rises: list[float], margin: float = PRACTICAL_MARGIN, climb: float | None = None) -> bool:
    """Whether a cell's curves have plateaued: ``rises`` holds each seed's mean return over the
    last 20% of its frames minus over the 20% before (:func:`elsllm_rl.analysis.late_rise`);
    the cell has plateaued when their mean is within the margin of zero, or within twice its
    standard error, and no seed rises or falls by more than ``climb`` (:func:`climb_bound`,
    MiniGrid's by default): one seed still climbing is not averaged away by the others' noise,
    nor is one whose policy collapsed at the end.

    Examples:
        >>> plateaued([0.001, -0.002, 0.0]), plateaued([0.15, 0.2, 0.1])
        (True, False)
        >>> plateaued([0.55, 0.0, -0.004])  # one seed found the task late: within 2 SE, still rising
        False
        >>> plateaued([0.0, -0.95, 0.001])  # one seed collapsed after solving: its final return is a dip
        False
    """
    rises = [x for x in rises if not math.isnan(x)]
    if not rises:
        return False
    bound = climb_bound() if climb is None else climb
    if max(abs(x) for x in rises) > bound:
        return False
    mean = statistics.mean(rises)
    se = math.sqrt(_var(rises) / len(rises))
    return abs(mean) <= max(margin, 2 * se)


def curves(rises: list[float], margin: float = PRACTICAL_MARGIN, climb: float | None = None) -> str:
    """A cell's curves in a word: ``plateaued`` by :func:`plateaued`; else ``rising`` (a seed
    rising past ``climb``, or the cell's mean rise above zero, where no seed fell past it) or
    ``falling`` (a seed fell past ``climb``, or the mean is below zero); ``unknown`` where no
    run's late rise is known (no metrics, or no episode in a window). A seed that climbs past
    the bound makes its cell ``rising`` whatever another seed did.

    Examples:
        >>> curves([0.001, -0.002]), curves([0.15, 0.2, 0.1]), curves([float("nan")])
        ('plateaued', 'rising', 'unknown')
        >>> curves([0.0, -0.95, 0.001]), curves([0.48, -0.95, 0.0])
        ('falling', 'rising')
    """
    if all(math.isnan(x) for x in rises):
        return "unknown"
    if plateaued(rises, margin, climb):
        return "plateaued"
    known = [x for x in rises if not math.isnan(x)]
    bound = climb_bound() if climb is None else climb
    if max(known) > bound:
        return "rising"
    if min(known) < -bound:
        return "falling"
    return "rising" if statistics.mean(known) > 0 else "falling"


def settled_together(a: str, b: str) -> str:
    """The word of two cells' curves for a comparison of them (:func:`curves`' words): either
    ``rising`` makes it ``rising``, else either ``falling`` makes it ``falling``; ``plateaued``
    otherwise (``unknown`` curves decide as plateaued ones do).

    Examples:
        >>> settled_together("plateaued", "falling"), settled_together("falling", "rising")
        ('falling', 'rising')
        >>> settled_together("plateaued", "unknown")
        'plateaued'
    """
    for word in ("rising", "falling"):
        if word in (a, b):
            return word
    return "plateaued"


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
    partial = f" ({len(ran)} of {len(envs)} tasks decided)" if len(ran) < len(envs) else ""
    some = any(verdicts[e][o] != "not run" for e in envs for o in baselines)
    if not ran:
        return f"{INCONCLUSIVE} (" + ("no task has enough seeds of every agent yet" if some else "not run") + ")", []
    if behind:
        return "does not hold", behind
    return ("holds" if len(on_par) == len(envs) else INCONCLUSIVE + partial), behind


def helm_inferior(helm_verdicts: list[str], tasks: int, ran: bool = False) -> str:
    """Figure 6: HELM significantly inferior to ELSLLM (ELSLLM ahead of HELM on every task).

    ``helm_verdicts``: the decided comparisons so far (``ran``: some were made, none decided).
    Behind anywhere, or level on most of the ``tasks``, decides it before every task has run.
    """
    if not helm_verdicts:
        return f"{INCONCLUSIVE} (" + ("no comparison decided yet" if ran else "not run") + ")"
    if any(x == "behind" for x in helm_verdicts) or helm_verdicts.count("level") > tasks / 2:
        return "does not hold"
    if len(helm_verdicts) == tasks and all(x == "ahead" for x in helm_verdicts):
        return "holds"
    return INCONCLUSIVE + (f" ({len(helm_verdicts)} of {tasks} tasks decided)" if len(helm_verdicts) < tasks else "")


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


def pretraining_helps(got: list[str], tasks: int) -> str:
    """What pre-training buys: ELSLLM (the pre-trained LM's belief) against one control
    (a random-weight LM, or no belief) over ``tasks`` tasks; ``got`` holds the comparisons'
    words, decided or not.

    Holds when ELSLLM is ahead on some task and behind on none, every task decided; does not
    hold when it is behind on some task, or level on every task (no gain the test could
    find: each cell's "level within ±X" says how large a gain would have been found).

    Examples:
        >>> pretraining_helps(["ahead", "level"], 2), pretraining_helps(["level", "level"], 2)
        ('holds', 'does not hold')
        >>> pretraining_helps(["ahead", "too few seeds"], 2)
        'inconclusive at this budget (1 of 2 tasks decided)'
    """
    decided = [x for x in got if x in DECIDED]
    if "behind" in decided:
        return "does not hold"
    if not decided:
        return f"{INCONCLUSIVE} (" + ("not run" if not got or set(got) == {"not run"} else "none decided") + ")"
    if len(decided) < tasks:
        return f"{INCONCLUSIVE} ({len(decided)} of {tasks} tasks decided)"
    return "holds" if "ahead" in decided else "does not hold"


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


def dtqn_reproduced(means: dict[str, float], paper: dict[str, float], solved: float = 0.9) -> str | None:
    """Table 1 rests on DTQN working: ``"not reproduced; claim not tested"`` when DTQN's mean
    final return here is below half the paper's on a task the paper's DTQN solved (a return
    of at least ``solved``), ``None`` when it is not (the claim is then judged).

    Examples:
        >>> dtqn_reproduced({"DoorKey-5x5": 0.14}, {"DoorKey-5x5": 0.94})
        'not reproduced; claim not tested'
        >>> dtqn_reproduced({"DoorKey-5x5": 0.9}, {"DoorKey-5x5": 0.94}) is None
        True
    """
    far = [e for e, m in paper.items() if m >= solved and e in means and means[e] < m / 2]
    return "not reproduced; claim not tested" if far else None


def lowest_first(per_seed: dict[str, list[float]], agents: list[str], best: str) -> str:
    """Table 2: ``best``'s value error lower than every other agent's, by :func:`compare` on
    the seeds' errors (each other agent's against ``best``'s, one family): holds when every
    other agent's error is higher, does not hold when one is lower; inconclusive otherwise
    (not every agent evaluated, too few seeds, a difference the seeds cannot resolve).
    """
    if any(a not in per_seed for a in agents):
        return f"{INCONCLUSIVE} (not run)"
    family = in_family({a: compare(per_seed[a], per_seed[best], margin=0.0) for a in agents if a != best}, margin=0.0)
    if any(c.verdict == "too few seeds" for c in family.values()):
        return f"{INCONCLUSIVE} (too few seeds)"
    if all(c.verdict == "ahead" for c in family.values()):
        return "holds"
    return "does not hold" if any(c.verdict == "behind" for c in family.values()) else INCONCLUSIVE
