"""REPORT.md: a verdict for every claim of the paper, with the tables it rests on."""
from __future__ import annotations

import functools
import json
import logging
import math
import os
import pathlib
import statistics

import numpy as np

from elsllm_rl.analysis import bootstrap_ci, late_rise, probability_of_improvement, return_auc
from elsllm_rl.experiments.claims import (
    ALPHA,
    DECIDED,
    INCONCLUSIVE,
    MIN_SEEDS,
    PRACTICAL_MARGIN,
    UNSETTLED,
    Comparison,
    against_paper,
    all_ahead,
    best_or_on_par,
    climb_bound,
    compare,
    curves,
    dtqn_reproduced,
    helm_inferior,
    in_family,
    long_tasks_unconverged,
    lowest_first,
    mixed_against,
    pretraining_helps,
    settled_together,
)
from elsllm_rl.experiments.jobs import Job, finished_in, settled
from elsllm_rl.experiments.plan import run_overrides, tuned_agents
from elsllm_rl.experiments.specs import (
    CONTROLS,
    EXPERIMENTS,
    LONG_TASKS,
    OPT_IN,
    PAPER_CLAIMS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    SPLIT_AGENTS,
    TABLE2_AGENTS,
    task_seeds,
)
from elsllm_rl.probes.report import summarize
from elsllm_rl.run import read_metrics

__all__ = ["read_aucs", "read_finals", "write_report"]

logger = logging.getLogger(__name__)


def stale_runs(results: pathlib.Path, name: str, budget: str) -> dict[str, dict]:
    """The runs under ``results`` (experiment ``name``) trained with other settings than the
    experiment gives them today (a sweep choice or a per-task value since changed): their
    directory name -> what differs. They are left out of every verdict until rerun."""
    if name not in EXPERIMENTS:
        return {}
    tuned = tuned_agents()
    out = {}
    for path in sorted(results.glob("*/summary.json")):
        s = json.loads(path.read_text())
        if not (path.parent / "config.json").is_file():
            continue
        job = Job.of_grid(results, s["agent"], s["env"], s["seed"], int(s.get("frames", 0)),
                          run_overrides(budget, name, s["agent"], tuned))
        done, diff = settled(int(s.get("frames", 0)), job.overrides, path.parent)
        if not done and diff:
            out[path.parent.name] = diff
    return out


def short_runs(results: pathlib.Path, name: str, budget: str) -> dict[str, tuple[int, int]]:
    """The runs under ``results`` (experiment ``name``) that ended short of the frames the plan
    gives their cell today (a task whose budget was since extended, as FourRooms' 600k and
    2,048,000 runs under its 4,096,000): their directory name -> ``(frames run, frames planned)``. A cell's
    verdict reads only runs at its plan's frames, never a mix of budgets; the shorter runs stay
    in the study's tables, described, and out of every verdict.

    Examples:
        >>> import pathlib, tempfile
        >>> short_runs(pathlib.Path(tempfile.mkdtemp()), "fig6", "cpu")
        {}
    """
    exp = EXPERIMENTS.get(name)
    if exp is None:
        return {}
    out = {}
    for path in _summaries(results):
        s = json.loads(path.read_text())
        if s.get("env") not in exp.envs[budget] or "frames" not in s:  # no frames written: it cannot be checked
            continue
        planned = exp.frames_for(s["env"], budget, s.get("agent"))
        if not finished_in(planned, path.parent):
            out[path.parent.name] = (int(s["frames"]), planned)
    return out


def _by_cell(runs: dict[str, dict[str, object]]) -> dict[tuple[str, str, object], list[str]]:
    """``{experiment: {run name: why}}`` grouped by (experiment, cell, why): the cell's seeds,
    in seed order, for REPORT.md's lines of runs left out of the verdicts.

    Examples:
        >>> _by_cell({"fig6": {"ppo_Unlock_s10": "short", "ppo_Unlock_s2": "short"}})
        {('fig6', 'ppo_Unlock', 'short'): ['2', '10']}
    """
    cells: dict[tuple[str, str, object], list[str]] = {}
    for name, found in runs.items():
        for run, why in found.items():
            cell, seed = run.rsplit("_s", 1)
            cells.setdefault((name, cell, why), []).append(seed)
    return {key: sorted(seeds, key=int) for key, seeds in sorted(cells.items())}


def evaluated_at(figures: dict, planned: int) -> bool:
    """Whether a Table 2 evaluation (``figures``, one run's JSON) is of a run at the plan's
    ``planned`` frames: Table 2 pools only those, one budget as every verdict reads."""
    return int(figures.get("frames", 0)) >= planned


def _summaries(results: pathlib.Path, skip=frozenset()):
    for path in sorted(results.glob("*/summary.json")):
        if path.parent.name not in skip:
            yield path


def read_finals(results: pathlib.Path, skip=frozenset(), greedy: bool = False) -> dict[tuple[str, str], list[float]]:
    """Final returns per (env, agent); NaN where no episode ended in a run's final window
    (``skip``: run directory names to leave out). ``greedy``: a run's greedy evaluation
    episodes (``final_eval_return``, DTQN's protocol) where it has them, else its training
    episodes'."""
    out: dict[tuple[str, str], list[float]] = {}
    for path in _summaries(results, skip):
        s = json.loads(path.read_text())
        value = s.get("final_return")
        if greedy and s.get("final_eval_episodes"):
            value = s.get("final_eval_return")
        out.setdefault((s["env"], s["agent"]), []).append(math.nan if value is None else float(value))
    return out


def read_rises(results: pathlib.Path, skip=frozenset()) -> dict[tuple[str, str], list[float]]:
    """Each run's late rise (:func:`~elsllm_rl.analysis.late_rise`: its mean return over the
    last 20% of its frames minus over the 20% before) per (env, agent); NaN without metrics."""
    out: dict[tuple[str, str], list[float]] = {}
    for path in _summaries(results, skip):
        s = json.loads(path.read_text())
        rise = late_rise(read_metrics(path.parent)) if (path.parent / "metrics.csv").is_file() else math.nan
        out.setdefault((s["env"], s["agent"]), []).append(rise)
    return out


def read_frames(results: pathlib.Path, skip=frozenset()) -> dict[tuple[str, str], int]:
    """The fewest frames of a cell's runs per (env, agent)."""
    out: dict[tuple[str, str], int] = {}
    for path in _summaries(results, skip):
        s = json.loads(path.read_text())
        key = (s["env"], s["agent"])
        out[key] = min(out.get(key, int(s.get("frames", 0))), int(s.get("frames", 0)))
    return out


def read_aucs(results: pathlib.Path, skip=frozenset()) -> dict[tuple[str, str], list[float]]:
    """Each run's area under its return curve (``return_auc``: the frame-weighted mean
    return over the run) per (env, agent), from the ``metrics.csv`` beside each summary."""
    out: dict[tuple[str, str], list[float]] = {}
    for path in _summaries(results, skip):
        s = json.loads(path.read_text())
        if (path.parent / "metrics.csv").is_file():
            auc = return_auc(read_metrics(path.parent), int(s["frames"]))
            out.setdefault((s["env"], s["agent"]), []).append(auc)
    return out


def _verdict_lines(title: str, claim: str, verdict: str, evidence: list[str]) -> list[str]:
    return [f"### {title}", "", f"**The paper's claim.** {claim}", "", f"**Verdict: {verdict}.**", "", *evidence, ""]


def _seed_counts(budget: str, name: str) -> str:
    """The seeds of an experiment's cells, as ``7 (10: ppo, elsllm on FourRooms, ...)``."""
    exp = EXPERIMENTS[name]
    base = exp.seeds[budget]
    more: dict[int, list[str]] = {}
    for env in exp.envs[budget]:
        n = task_seeds(budget, name, env)
        if n != base:
            more.setdefault(n, []).append(env)
    extra = "; ".join(f"{n} on {', '.join(envs)} for {', '.join(a for a in exp.agents if a in SPLIT_AGENTS)}"
                      for n, envs in sorted(more.items()))
    return f"{base} ({extra})" if extra else str(base)


def _cell(c: Comparison, words: dict[str, str] | None = None) -> str:
    """A table cell of a :class:`~elsllm_rl.experiments.claims.Comparison`:
    ``ahead (+0.270, p 0.004)``, ``level within ±0.12 (+0.003, p 0.84)`` (``p 0.002`` below 0.01),
    ``too few seeds (3 and 3; +0.030)``, ``still rising at 600k (+0.020)``,
    ``fell late at 600k (-0.300)``."""
    word = (words or {}).get(c.verdict, c.verdict)
    if math.isnan(c.difference):
        return word
    if c.verdict in ("ahead", "behind"):
        return f"{word} ({c.difference:+.3f}, p {c.p:.3f})"
    if c.verdict == "level":
        # two decimals, three below 0.01 (a difference real but under the margin is level too)
        p = f"{c.p:.2f}" if c.p >= 0.01 else f"{c.p:.3f}"
        return f"{word} within ±{c.detectable:.2f} ({c.difference:+.3f}, p {p})"
    if c.verdict == "too few seeds" and c.needed:
        return (f"{word} for a family of {c.family} ({c.seeds[0]} and {c.seeds[1]}; needs {c.needed} a side; "
                f"{c.difference:+.3f})")
    if c.verdict == "too few seeds":
        return f"{word} ({c.seeds[0]} and {c.seeds[1]}; {c.difference:+.3f})"
    if c.verdict in UNSETTLED.values():
        return f"{word} at {(c.frames or 0) // 1000}k ({c.difference:+.3f})"
    return f"{word} ({c.difference:+.3f})"


def _curve(rises: list[float] | None, climb: float | None = None) -> str:
    """A cell's curves in a word (:func:`~elsllm_rl.experiments.claims.curves`; a seed's
    ``climb`` bound: :func:`~elsllm_rl.experiments.claims.climb_bound`); ``unknown`` where
    its runs' metrics are not known."""
    return curves(rises or [], climb=climb)


def _comparisons(finals, envs, agent, others, rises=None, frames=None,
                 climb=None) -> dict[tuple[str, str], Comparison]:
    """``agent`` against each of ``others`` on each task, as one family (Holm): a cell whose
    curves have not plateaued (``rises``, :func:`read_rises`; a seed's ``climb`` bound)
    decides nothing."""
    out = {}
    for env in envs:
        for o in others:
            if (env, agent) in finals and (env, o) in finals:
                curve = "plateaued" if rises is None else settled_together(
                    _curve(rises.get((env, agent)), climb), _curve(rises.get((env, o)), climb))
                out[(env, o)] = compare(finals[(env, agent)], finals[(env, o)], curve=curve,
                                        frames=(frames or {}).get((env, agent)))
    return in_family(out)


def _pairwise(finals, envs, agent, others, rises=None, frames=None,
              climb=None, absent: str = "not run"
              ) -> tuple[list[str], dict[str, dict[str, str]], dict[str, dict[str, str]]]:
    """The table of ``agent`` against ``others`` per task, each cell's verdict (``not run``
    where a side has no runs; ``absent`` the table's word for it) and each cell's text as the
    table writes it (``level within ±0.01 (+0.004, p 0.01)``), both keyed by task, then other."""
    family = _comparisons(finals, envs, agent, others, rises, frames, climb)
    rows = ["| task | " + " | ".join(f"{agent} vs {o}" for o in others) + " |",
            "| --- | " + " | ".join("---" for _ in others) + " |"]
    verdicts: dict[str, dict[str, str]] = {}
    texts: dict[str, dict[str, str]] = {}
    for env in envs:
        for o in others:
            c = family.get((env, o))
            verdicts.setdefault(env, {})[o] = c.verdict if c else "not run"
            texts.setdefault(env, {})[o] = _cell(c) if c else absent
        rows.append(f"| {env} | " + " | ".join(texts[env][o] for o in others) + " |")
    return rows, verdicts, texts


def _view_rows(rgb, symbolic, envs: list[str], agents: list[str]) -> list[str]:
    """One row per (task, agent) run on both views: the mean final return on each (seeds
    in brackets) and the RGB view against the symbolic one: *higher*, *lower* or *level* by
    :func:`compare`'s rule, the rows one family."""
    rows = ["| task | agent | symbolic (seeds) | RGB (seeds) | RGB against symbolic |",
            "| --- | --- | --- | --- | --- |"]
    family = in_family({(env, agent): compare(rgb[(env, agent)], symbolic[(env, agent)])
                        for env in envs for agent in agents if (env, agent) in rgb and (env, agent) in symbolic})

    def mean(values: list[float]) -> str:
        kept = [x for x in values if not math.isnan(x)]
        return f"{statistics.mean(kept):.3f} ({len(values)})" if kept else f"no episode ended ({len(values)})"

    for env in envs:
        for agent in agents:
            if (env, agent) not in rgb or (env, agent) not in symbolic:
                continue
            read = _cell(family[(env, agent)], {"ahead": "higher", "behind": "lower"})
            rows.append(f"| {env} | {agent} | {mean(symbolic[(env, agent)])} | {mean(rgb[(env, agent)])} | {read} |")
    return rows


def _random_floor(results: pathlib.Path, skip=frozenset()) -> dict[str, list[float]]:
    """The random policy's episode returns per task (``random_policy_returns``' JSON there)."""
    path = results / "random_policy.json"
    return {e: r["returns"] for e, r in json.loads(path.read_text()).items()} if path.is_file() else {}


def _means_rows(finals, envs: list[str], agents: list[str], floor: dict[str, list[float]] | None = None) -> list[str]:
    """One row per task: each agent's mean final return with its 95% bootstrap interval
    over seeds (``not run`` where it has no run there); with ``floor`` (episode returns of
    the random policy per task) a first column of its mean and interval over episodes, and
    each agent *above*, *below* or *level with* it by :func:`compare`'s rule (its seeds
    against the policy's episodes: descriptive, read from 3 seeds)."""
    head = (["random policy"] if floor is not None else []) + agents
    rows = ["| task | " + " | ".join(head) + " |", "| --- | " + " | ".join("---" for _ in head) + " |"]
    for env in envs:
        cells = []
        base = (floor or {}).get(env)
        if floor is not None:
            cells.append("not played" if not base else
                         "{:.2f} [{:.2f}, {:.2f}] ({} episodes)".format(*bootstrap_ci(base), len(base)))
        for agent in agents:
            values = [x for x in finals.get((env, agent), []) if not math.isnan(x)]
            if (env, agent) not in finals:
                cells.append("not run")
            elif not values:
                cells.append("no episode ended")
            else:
                mean, low, high = bootstrap_ci(values)
                cell = f"{mean:.2f} [{low:.2f}, {high:.2f}] ({len(values)})"
                if base:
                    v = compare(values, base, min_seeds=3).verdict
                    side = {"ahead": "above", "behind": "below", "level": "level with"}.get(v)
                    cell += f", {side} random" if side else ""
                cells.append(cell)
        rows.append(f"| {env} | " + " | ".join(cells) + " |")
    return rows


def by_budget_alone(budget: str, name: str) -> str | None:
    """The verdict of an experiment whose plan at ``budget`` has fewer seeds a cell than a
    comparison needs (:data:`MIN_SEEDS`): inconclusive by its budget alone, whatever its runs
    show; ``None`` where the plan's seeds can decide it.

    Examples:
        >>> print(by_budget_alone("cpu", "fig7").replace(", at", ",\\n at"))
        inconclusive by budget alone (3 seeds a cell, fewer than a comparison needs,
         at 50,000 frames a run: 0.2% of the paper's 25,000,000)
        >>> by_budget_alone("cpu", "fig8") is None
        True
    """
    exp = EXPERIMENTS[name]
    seeds = exp.seeds[budget]
    if seeds >= MIN_SEEDS:
        return None
    env = exp.envs[budget][0]
    here, paper = exp.frames_for(env, budget), exp.frames_for(env, "paper")
    return (f"inconclusive by budget alone ({seeds} seeds a cell, fewer than a comparison needs, at {here:,} frames "
            f"a run: {100 * here / paper:.2g}% of the paper's {paper:,})")


def _ahead_claim(finals, envs: list[str], others: list[str], title: str, claim: str,
                 decisive: list[str] | None = None, note: str | None = None, rises=None, frames=None,
                 climb=None, short_plan: str | None = None, absent: str = "not run") -> list[str]:
    """A claim that ELSLLM is ahead of ``others``: the pairwise table over ``envs`` and the
    verdict over the ``decisive`` tasks (all of ``envs`` by default), ``note`` below the table;
    ``short_plan`` (:func:`by_budget_alone`) in place of a plain *inconclusive* where the plan's
    seeds could not have decided it (runs with more seeds than the plan are judged as they come)."""
    rows, v, _ = _pairwise(finals, envs, "elsllm", others, rises, frames, climb, absent)
    got = [x for e in (envs if decisive is None else decisive) for x in v.get(e, {}).values()]
    verdict = all_ahead(got)
    return _verdict_lines(title, claim, short_plan if short_plan and verdict == INCONCLUSIVE else verdict,
                          rows + (["", note] if note else []))


def _table1(finals, envs) -> tuple[str, str, str, list[str]]:
    """Table 1's claim, DTQN's numbers here beside the paper's, and the verdict."""
    rows = ["| task | DTQN here: mean [95% CI] | seeds | the paper's mean ± std | here against the paper |",
            "| --- | --- | --- | --- | --- |"]
    means = {}
    for env in envs:
        seed_mean, seed_std = PAPER_TABLE1[env]
        values = [x for x in finals.get((env, "dtqn"), []) if not math.isnan(x)]
        if (env, "dtqn") not in finals:
            rows.append(f"| {env} | not run | 0 | {seed_mean:.2f} ± {seed_std:.2f} | - |")
            continue
        mean, low, high = bootstrap_ci(values)                      # NaNs when no value
        enough = len(values) >= MIN_SEEDS
        if enough:
            means[env] = mean
        against = against_paper(mean, low, high, seed_mean) if enough or not values else "too few seeds"
        rows.append(f"| {env} | {mean:.3f} [{low:.3f}, {high:.3f}] | {len(finals[(env, 'dtqn')])} | "
                    f"{seed_mean:.2f} ± {seed_std:.2f} | {against} |")
    all_means = {e: statistics.mean(v) for e in envs if (v := [x for x in finals.get((e, "dtqn"), [])
                                                                    if not math.isnan(x)])}
    verdict = (dtqn_reproduced(all_means, {e: m for e, (m, _) in PAPER_TABLE1.items()})
               or long_tasks_unconverged(means, [e for e in envs if e in LONG_TASKS]))
    return ("Table 1: DTQN on the seven MiniGrid tasks",
            ("DTQN (its paper's hyperparameters) does not fully converge on FourRooms, RedBlueDoors-6x6 and Unlock "
             "within the budget (here: a final return below 0.9). The paper's Table 1: DK5 0.94 ± 0, DK6 0.31 ± 0.29, "
             "DOR 0.94 ± 0, FR 0.09 ± 0.02, KC 0 ± 0, RBD 0 ± 0, Unlock 0.64 ± 0.3."),
            verdict, rows)


#: the probe table beside "What pre-training buys": the belief of each LM, and the token
PROBE_ROWS = ("ELSLLM h_t", "ELSLLM h_t, random LM weights", "token (memory-free)")
_CONTROL_NAMES = {"elsllm_random_lm": "a random-weight LM", "elsllm_zero_belief": "a zero belief"}


def _pretraining(title: str, finals, envs: list[str], rises, frames, probes: pathlib.Path | None,
                 shown: str = "", climb: float | None = None, absent: str = "not run") -> list[str]:
    """"What pre-training buys": ELSLLM against each control per task (one family, Holm),
    a verdict per control, the probability of improvement across tasks, and the probe table
    of the LMs' beliefs where the probe studies are committed (``probes``, named ``shown``)."""
    rows, v, _ = _pairwise(finals, envs, "elsllm", list(CONTROLS), rises, frames, climb, absent)
    lines = [f"### {title}", "",
             ("Not a claim of the paper: its premise, that the pre-trained LM's knowledge makes the better belief, "
              "which no experiment of the paper isolates. ELSLLM (Figure 6's cells) against two controls at "
              "ELSLLM's tuned settings (`same_as: elsllm`), on the same tasks, frames and seeds: "
              "`elsllm_random_lm` (the same LM, JLP and retrieval, the LM's weights re-initialised by its own "
              "initialisation) and `elsllm_zero_belief` (ELSLLM's network with the belief replaced by zeros: "
              "its shape and width, no memory)."), "", *rows, ""]
    for control in CONTROLS:
        got = [v[e][control] for e in envs]
        lines.append(f"**ELSLLM ahead of {_CONTROL_NAMES[control]} somewhere and behind it nowhere: "
                     f"{pretraining_helps(got, len(envs))}.**")
        lines.append("")
    shared = [e for e in envs if all(len(finals.get((e, a), [])) for a in ("elsllm", *CONTROLS))]
    if len(shared) > 1:
        lines += [(f"Across the {len(shared)} tasks with runs of all three: P(an ELSLLM run's final return > the "
                   f"control's run's) on a task drawn uniformly, runs within {PRACTICAL_MARGIN} tying (95% stratified "
                   "bootstrap interval; 0.5 is level):"), "", "| ELSLLM over | P(improvement) | 95% CI |",
                  "| --- | --- | --- |"]
        ours = {e: np.array(finals[(e, "elsllm")]) for e in shared}
        for control in CONTROLS:
            p, lo, hi = probability_of_improvement(ours, {e: np.array(finals[(e, control)]) for e in shared},
                                                   margin=PRACTICAL_MARGIN)
            lines.append(f"| {control} | {p:.2f} | [{lo:.2f}, {hi:.2f}] |")
        lines.append("")
    dirs = [probes / e for e in [*envs, "RandomMaze"] if probes and (probes / e / "probes.csv").is_file()]
    if dirs:
        lines += [(f"Beside it, what a linear probe reads of the simulator's state from each belief (mean normalised "
                   f"probe score: 0 chance, 1 perfect; [{shown}/]({shown}/README.md), `recipes/probe.py`):"), "",
                  summarize(dirs, features=PROBE_ROWS, grid=False).rstrip("\n"), ""]
    return lines


def _short_evaluations(folder: pathlib.Path, planned: int) -> list[str]:
    """Table 2's note on the committed evaluations of runs shorter than the plan's frames: kept
    under ``folder``, left out of the table (it reads one budget)."""
    short: dict[tuple[str, int], list[str]] = {}
    for path in sorted(folder.glob("*_Unlock_s*.json")):
        figures = json.loads(path.read_text())
        if not evaluated_at(figures, planned):
            key = (figures.get("agent", "?"), int(figures.get("frames", 0)))
            short.setdefault(key, []).append(str(figures.get("seed")))
    if not short:
        return []
    return ["", "Left out, as evaluations of runs shorter than the plan's " + f"{planned:,} frames (kept under "
            "`table2/`): " + "; ".join(f"{a} seeds {', '.join(seeds)} ({ran:,} frames)"
                                      for (a, ran), seeds in sorted(short.items())) + "."]


def write_report(budget: str, out: pathlib.Path, only: list[str], path: pathlib.Path | None = None,
                 probes: pathlib.Path | None = None) -> pathlib.Path:
    """REPORT.md (at ``path``, default ``out/REPORT.md``): a verdict per claim of the paper,
    from the runs reported under ``out``.

    Every claim of the paper gets its verdict whichever experiments ``only`` names (a claim
    whose runs are not there yet reads *inconclusive at this budget (not run)*); the opt-in
    sections (:data:`~elsllm_rl.experiments.specs.OPT_IN`) are written when named or when their
    results are under ``out``; ``probes`` (default ``out/../probes``, where committed) holds the
    probe studies set beside "What pre-training buys"."""
    path = path or out / "REPORT.md"
    probes = probes if probes is not None else out.parent / "probes"
    # every claim of the paper, whichever experiments ran this time: the ones not run yet say so
    claims = [*PAPER_CLAIMS, *only] + [name for name in OPT_IN if (out / name).is_dir()]
    prefix = "" if path.parent == out else f"{out.relative_to(path.parent)}/"
    lines = [f"# Reproducing the paper: verdicts at the `{budget}` budget", "",
             (f"Written by `recipes/reproduce.py --budget {budget}` from the runs reported beside it. A verdict is "
              "*holds*, *does not hold* or *inconclusive at this budget* (*by budget alone* where the plan's seeds "
              "a cell are fewer than a comparison needs). Pairwise comparisons are of the final "
              "return (mean over the episodes of each run's last 20,480 frames) over seeds, by an exact permutation "
              f"test of the difference of the means: *ahead*/*behind* when its p is below {ALPHA} after Holm's "
              "adjustment over the claim's family of comparisons (so the chance of any false call in a claim stays "
              f"at {ALPHA}) and the difference is at least {PRACTICAL_MARGIN} (about 3 steps of a MiniGrid "
              "episode); *level within ±X* otherwise, X the difference the test finds 80% of the time at those "
              f"seeds and that spread, at Holm's strictest level ({ALPHA} over the family's size). A cell needs "
              f"{MIN_SEEDS} seeds (*too few seeds* below: 3 against 3 can never reach p 0.05), and more in a large "
              "family: the smallest p of 5 against 5 is 2/252 = 0.0079, above 0.05/7, so a family of 7 to 28 "
              "comparisons needs 6 or 7 seeds a side (`seeds_for_family`; *too few seeds for a family of M ... "
              "needs K a side* says so, whatever the difference), and a final-return verdict needs plateaued curves "
              "(*still rising at N frames*: "
              "the mean return of a cell's last 20% of frames above the 20% before by more than the margin and "
              "twice its standard error, or one seed's by more than a quarter of the success threshold, "
              f"{climb_bound():g} on MiniGrid: a seed that found the task late; *fell late at N frames* where "
              "the mean fell by as much, or one seed's by more than the same bound: a policy that collapsed "
              "after solving, whose final return is a dip and not where it settles). The rule's false-call rate is "
              "measured on simulated agents at the spreads of these runs (`tests/experiments/test_claims.py`). A "
              "verdict reads only the runs at its cell's planned frames, never a mix of budgets (runs shorter than "
              "the plan, and stale ones, are listed below and left out)."), ""]
    lines += ["| experiment | frames per run here | the paper's | seeds a cell (the plan) | results |",
              "| --- | --- | --- | --- | --- |"]

    def fmt(d: dict[str, int]) -> str:
        return ", ".join(f"{v:,}" for v in sorted(set(d.values())))

    for name, exp in EXPERIMENTS.items():
        paper = {e: exp.frames_for(e, "paper") for e in exp.envs["paper"]}
        here = {e: exp.frames_for(e, budget) for e in exp.envs[budget]}
        scaled = "; ".join(f"{a}: x{k:g}" for a, k in exp.scale.get(budget, {}).items())
        link = (f"[{prefix}{name}/]({prefix}{name}/README.md)" if (out / name / "README.md").is_file()
                else f"not run here (`--only {name}`)")
        lines.append(f"| {exp.title} | {fmt(here)}{f' ({scaled})' if scaled else ''} | {fmt(paper)} | "
                     f"{_seed_counts(budget, name)} | {link} |")
    lines.append("")

    stale = {name: stale_runs(out / name, name, budget) for name in EXPERIMENTS if (out / name).is_dir()}
    cells = _by_cell({name: {run: tuple(f"{k} {a!r} -> {b!r}" for k, (a, b) in diff.items())
                             for run, diff in runs.items()} for name, runs in stale.items()})
    if cells:
        lines += [("Left out of every verdict until they are rerun, as stale (trained with settings that have "
                   "since changed): " + "; ".join(f"{name} {cell} seeds {', '.join(seeds)} ({', '.join(what)})"
                                                  for (name, cell, what), seeds in cells.items()) + "."), ""]

    short = {name: short_runs(out / name, name, budget) for name in EXPERIMENTS if (out / name).is_dir()}
    cells = _by_cell({name: {run: ran for run, ran in runs.items() if run not in stale.get(name, {})}
                      for name, runs in short.items()})
    if cells:
        lines += [("Left out of every verdict, as shorter than the plan's frames for their cell today (a verdict "
                   "never mixes budgets; they stay in the study's tables): "
                   + "; ".join(f"{name} {cell} seeds {', '.join(seeds)} ({ran:,} frames; the plan's {planned:,})"
                               for (name, cell, (ran, planned)), seeds in cells.items()) + "."), ""]
    left_out = {name: frozenset(stale.get(name, {})) | frozenset(short.get(name, {})) for name in short}

    def section(name, read=read_finals):
        return read(out / name, skip=left_out.get(name, frozenset())) if (out / name).is_dir() else {}

    def absent(*names):  # a table's word for a comparison without runs at the plan's frames and settings
        left = any(short.get(n) or stale.get(n) for n in names)
        return "not run (at the plan's frames and settings)" if left else "not run"

    def plateau_inputs(name):  # what the plateau rule reads: runs' late rises, cells' frames, a seed's bound
        return {"rises": section(name, read_rises), "frames": section(name, read_frames),
                "climb": climb_bound(EXPERIMENTS[name].threshold), "absent": absent(name)}

    if "fig6" in claims or "table1" in claims:
        finals = section("fig6")
        envs = EXPERIMENTS["fig6"].envs[budget]
        base = ["ppo", "lstm_ppo", "dtqn", "helm"]
        rows, v, texts = _pairwise(finals, envs, "elsllm", base, **plateau_inputs("fig6"))
        verdict, behind = best_or_on_par(v, envs, base)
        lines += _verdict_lines(
            "Figure 6: ELSLLM best or on par with the strongest baseline on every MiniGrid task",
            "ELSLLM consistently achieves either the best results or on par with the strongest baseline.",
            verdict, [*rows, "", f"Behind some baseline on: {', '.join(behind) or 'none'}."])
        with_helm = [e for e in envs if v[e]["helm"] != "not run"]
        helm_v = [v[e]["helm"] for e in with_helm if v[e]["helm"] in DECIDED]
        lines += _verdict_lines(
            "Figure 6: HELM significantly inferior to ELSLLM", "HELM ... remains significantly inferior to ELSLLM.",
            helm_inferior(helm_v, len(envs), ran=bool(with_helm)),
            ["ELSLLM vs HELM per task: " + "; ".join(e + " " + texts[e]["helm"] for e in with_helm) + "."
             if with_helm else "ELSLLM vs HELM per task: not run."])
        rows_l, vl, _ = _pairwise(finals, envs, "lstm_ppo", ["ppo"], **plateau_inputs("fig6"))
        got = [vl[e]["ppo"] for e in envs if vl[e]["ppo"] in DECIDED]
        lines += _verdict_lines(
            "Figure 6: LSTM-PPO mixed against memory-free PPO",
            "LSTM-PPO exhibits mixed performance compared to memory-free PPO: outperforming on certain tasks while "
            "underperforming on others.",
            mixed_against(got, len(envs)), rows_l)
        lines += _verdict_lines(*_table1(section("fig6", functools.partial(read_finals, greedy=True)), envs))
        dtqn_runs = [json.loads(p.read_text()) for p in _summaries(out / "fig6", left_out.get("fig6", frozenset()))]
        dtqn_runs = [r for r in dtqn_runs if r.get("agent") == "dtqn"]
        greedy = sum(1 for r in dtqn_runs if r.get("final_eval_episodes"))
        lines += [(f"DTQN's return is its greedy evaluation episodes' (epsilon 0, as its reference code scores it; "
                   f"issue 45) where a run has them, else its training episodes' at its final epsilon: {greedy} of "
                   f"the {len(dtqn_runs)} DTQN runs read here have greedy evaluations."), ""]
    if "fig5" in claims:
        lines += _ahead_claim(
            section("fig5"), ["RandomMaze"], ["ppo", "lstm_ppo"],
            "Figure 5: ELSLLM ahead of PPO and LSTM-PPO on RandomMaze",
            "ELSLLM shows consistent advantages across RandomMaze, Minigrid and Procgen Maze tasks.",
            **plateau_inputs("fig5"))
    if "fig7" in claims:
        envs = EXPERIMENTS["fig7"].envs[budget]
        lines += _ahead_claim(
            section("fig7"), envs, ["ppo", "lstm_ppo", "helm"],
            "Figure 7: ELSLLM ahead on Dodgeball and Miner; every method fails on Caveflyer",
            "On the Dodgeball and Miner tasks, ELSLLM exhibits clear advantages ... All four methods fail ... in "
            "the Caveflyer task.",
            decisive=[e for e in envs if e in ("procgen:dodgeball", "procgen:miner")],
            note="Every agent runs at its MiniGrid sweep choice (`settings=tuned`); none was tuned on Procgen.",
            short_plan=by_budget_alone(budget, "fig7"), **plateau_inputs("fig7"))
        # the Caveflyer half of the claim has no threshold in the paper: the returns are shown, not judged
        lines += [("Each agent's final return (mean [95% CI] over seeds, seeds in brackets; a percentile interval "
                   "over 3 seeds covers about 75%, not 95%), beside the uniform-random policy's (over its episodes, "
                   "on levels apart from the training seeds'): an agent *above random* (its seeds against the "
                   "policy's episodes by the permutation test, unadjusted: descriptive) has learned something by "
                   "this budget. The verdict is on Dodgeball and Miner. The Caveflyer half "
                   "of the claim (every method fails) is not judged: the paper sets no return below which a method "
                   "fails, and far short of the paper's budget a return level with random does not tell failing "
                   "from not having learned yet."), "",
                  *_means_rows(section("fig7"), envs, ["ppo", "lstm_ppo", "helm", "elsllm"],
                               section("fig7", _random_floor)), ""]
    if "fig8" in claims:
        lines += _ahead_claim(
            section("fig8"), ["Unlock"], ["elsllm_train_input", "elsllm_train_llm"],
            "Figure 8: ELSLLM ahead of TrainInput and TrainLLM on Unlock",
            "The JLP modality alignment and the pre-trained LLM knowledge each contribute (the full model ahead of "
            "both ablations).",
            note="All three run at ELSLLM's tuning-sweep settings (the ablations were not swept: "
                 "`same_as: elsllm` in elsllm_rl/run/configs/tuned.yaml), so they differ only in the memory path.",
            **plateau_inputs("fig8"))
        # the paper's Figure 8 is curves: how early each variant learns, beside the verdict's final return
        ablations = ["elsllm_train_input", "elsllm_train_llm"]
        rows, *_ = _pairwise(section("fig8", read_aucs), ["Unlock"], "elsllm", ablations)
        lines += [
            (
                "The area under the return curve (the frame-weighted mean return over each run, which rewards "
                "learning early; not part of the verdict above), by the same rule:"
            ),
            "",
            *rows,
            "",
        ]
    if "fig6rgb" in claims:
        rgb_envs, rgb_agents = EXPERIMENTS["fig6rgb"].envs[budget], EXPERIMENTS["fig6rgb"].agents
        baselines = [a for a in rgb_agents if a != "elsllm"]
        finals, symbolic = section("fig6rgb"), section("fig6")
        rows, *_ = _pairwise(finals, rgb_envs, "elsllm", baselines, **plateau_inputs("fig6rgb"))
        rows_symbolic, *_ = _pairwise(symbolic, rgb_envs, "elsllm", baselines, **plateau_inputs("fig6"))
        lines += [
            "### The RGB partial view (not a claim of the paper: its own observation, issue 14)",
            "",
            "ELSLLM against PPO and HELM on the 56x56 RGB view, where the CNN's encoding is weaker:",
            "",
            *rows,
            "",
            "The same comparisons on the symbolic view (Figure 6's runs):",
            "",
            *rows_symbolic,
            "",
            (
                "Each agent's final return on the two views (mean over seeds), and the RGB view against the "
                "symbolic one by the same rule (*higher* or *lower* in place of ahead and behind; the rows one "
                "family):"
            ),
            "",
            *_view_rows(finals, symbolic, rgb_envs, rgb_agents),
            "",
        ]
    for name in ("pretraining", "pretrainingrgb"):
        if name in claims:
            base, exp = OPT_IN[name], EXPERIMENTS[name]
            merged = {}
            for read in (read_finals, read_rises, read_frames):
                cells = {k: x for k, x in section(base, read).items() if k[1] == "elsllm"}
                merged[read] = {**cells, **section(name, read)}
            lines += _pretraining(exp.title, merged[read_finals], exp.envs[budget], merged[read_rises],
                                  merged[read_frames], probes if name == "pretraining" else None,
                                  os.path.relpath(probes, path.parent), climb_bound(exp.threshold), absent(base, name))
    if "table2" in claims:
        table_path = out / "table2" / "value_error.json"
        table = json.loads(table_path.read_text()) if table_path.is_file() else {}
        rows = [
            "| agent | value MSE here [95% CI] | seeds (MSE each) | states | the paper's MSE "
            "| here against the paper |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for a in TABLE2_AGENTS:
            r = table.get(a)
            each = ", ".join(f"s{s} {m:.4f}" for s, m in (r or {}).get("per_seed", {}).items())
            rows.append(
                f"| {a} | "
                + (
                    f"{r['mse']:.4f} [{r['low']:.4f}, {r['high']:.4f}] | {each} | {r['states']}"
                    if r
                    else "not run | - | -"
                )
                + f" | {PAPER_TABLE2[a]} | "
                + (against_paper(r["mse"], r["low"], r["high"], PAPER_TABLE2[a], lower_is_better=True) if r else "-")
                + " |"
            )
        order_here = sorted(table, key=lambda a: table[a]["mse"])
        order_paper = sorted(PAPER_TABLE2, key=PAPER_TABLE2.get)
        lines += _verdict_lines(
            "Table 2: ELSLLM's value estimates the most accurate on Unlock",
            "ELSLLM's estimated V-values are the most accurate (MSE: ELSLLM 0.0004 < HELM 0.0098 < PPO 0.0207 < "
            "LSTM-PPO 0.1686).",
            lowest_first({a: list(r["per_seed"].values()) for a, r in table.items()}, TABLE2_AGENTS, "elsllm"),
            [
                *rows,
                "",
                f"Order here (lowest first): {', '.join(order_here) or 'n/a'}; "
                f"the paper's: {', '.join(order_paper)}.",
                *_short_evaluations(out / "table2", EXPERIMENTS["fig6"].frames_for("Unlock", budget)),
            ],
        )
    # whole or not at all: two reproduce commands (fig7 and fig8 in two shells) may write it at once
    partial = path.with_name(f".{path.name}.{os.getpid()}")
    partial.write_text("\n".join(lines) + "\n")
    os.replace(partial, path)
    logger.info("wrote %s", path)
    return path
