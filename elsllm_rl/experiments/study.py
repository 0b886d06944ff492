"""A study: a grid of agents x envs x seeds trained through the job pool, and its report.

A finished run (its summary covers the budget) is skipped and a stopped one resumes from
its checkpoint, so a study can be stopped and restarted at will; a run whose files an
earlier report committed under the results folder counts as finished.
"""
from __future__ import annotations

import json
import logging
import math
import pathlib
import shutil
import statistics
from collections import Counter, defaultdict

import numpy as np

from elsllm_rl.analysis import (
    bootstrap_ci,
    frames_to_return,
    iqm,
    late_rise,
    probability_of_improvement,
    stratified_bootstrap_ci,
    training_seconds,
)
from elsllm_rl.analysis.figures import plot_metric_panels, plot_task_grid
from elsllm_rl.analysis.run_cost import cpu_time_line
from elsllm_rl.experiments.claims import PRACTICAL_MARGIN, climb_bound, curves
from elsllm_rl.experiments.jobs import Job, finished_in, set_aside, settled
from elsllm_rl.run import RunDir, plot_runs, read_metrics
from elsllm_rl.run.run_dir import path_safe

__all__ = ["grid_jobs", "report_study"]

logger = logging.getLogger(__name__)


def grid_jobs(envs: list[str], agents: list[str], seeds: list[int], total_frames: int, root: str | pathlib.Path,
              overrides: list[str] = (), parallel: int = 1, results: str | pathlib.Path | None = None) -> list[Job]:
    """The job of every run of the grid still to do, in grid order (env, seed, agent).

    A run is done when it has finished its budget, here or in ``results``, with the
    configuration its overrides make today (:func:`~elsllm_rl.experiments.jobs.settled`);
    one finished with other settings is stale: it runs again (a stale run directory under
    ``root`` is kept aside as ``<name>.stale``).

    Args:
        envs, agents, seeds: the grid.
        total_frames: every run's budget.
        root: where the run directories go (``<agent>_<env>_s<seed>``).
        overrides: train overrides of every run.
        parallel: how many run at once (each gets its share of the cores).
        results: a report folder (:func:`report_study`'s ``out``): runs committed there are done.
    """
    jobs = []
    for env in envs:
        for seed in seeds:
            for agent in agents:
                job = Job.of_grid(root, agent, env, seed, total_frames, overrides, parallel)
                run = job.run
                # done here, or done in an earlier session and its files committed by a report
                committed = pathlib.Path(results) / run.path.name if results else None
                done, stale = settled(total_frames, job.overrides, run, committed)
                if done:
                    logger.info("done already: %s", run.path)
                    continue
                if stale:
                    changed = ", ".join(f"{key} {old!r} -> {new!r}" for key, (old, new) in stale.items())
                    logger.warning("%s was trained with other settings (%s): it runs again", run.path, changed)
                    if finished_in(total_frames, run) and (moved := set_aside(run)) is not None:
                        logger.warning("the stale run directory is kept as %s", moved)
                jobs.append(job)
    return jobs


def report_study(root: str | pathlib.Path, out: str | pathlib.Path, threshold: float = 0.8, title: str | None = None,
                 floor: pathlib.Path | None = None) -> pathlib.Path:
    """Copies the finished runs of ``root`` into ``out`` and writes ``out/README.md``.

    ``out`` keeps each run's ``metrics.csv``, ``summary.json`` and ``config.json``; the
    table covers every run in ``out``, those copied there by earlier reports included, so
    a study spread over sessions (or clones) reports all its committed runs. The README
    has the final-window figures (mean ± std over seeds, the final return's bootstrap
    interval), each seed's final return and whether each cell's curves have plateaued,
    the frames to ``threshold``, the across-task IQM and probability of
    improvement, the CPU time, one curve PNG per env and a figure of every task
    (``title``: its title before the frames per run), and each env's configuration.
    ``floor``: the uniform-random policy's returns per task (a JSON
    ``{task: {"returns": [...]}}``), drawn as a dashed line and stated under the table.

    Returns:
        The README's path.

    Raises:
        FileNotFoundError, ValueError: a ``floor`` that is missing or unreadable.
    """
    root, out = pathlib.Path(root), pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_env: dict[str, list[pathlib.Path]] = defaultdict(list)
    by_agent: dict[str, dict[str, list[pathlib.Path]]] = defaultdict(lambda: defaultdict(list))
    finals: dict[tuple[str, str], list[dict]] = defaultdict(list)
    configs: dict[tuple[str, str], dict] = {}  # the first run's config of each (env, agent)
    seconds: dict[str, float] = defaultdict(float)  # training time per agent
    threads: Counter = Counter()  # timed runs per torch thread count
    # the finished runs of ROOT join those committed in OUT by earlier reports (an earlier
    # session's runs, whose run directories may be gone): the tables cover the folder. A run
    # resumed to more frames and still under way is not copied: its new metrics and config
    # would sit beside its earlier finish's summary (OUT keeps that finish until the new one)
    for summary_path in sorted(root.glob("*/summary.json")):
        if not RunDir(summary_path.parent).finished_as_configured():
            logger.info("%s is under way (resumed to more frames): its committed copy stays as it was",
                        summary_path.parent)
            continue
        dest = out / summary_path.parent.name
        dest.mkdir(exist_ok=True)
        for name in ("metrics.csv", "summary.json", "config.json"):
            if (summary_path.parent / name).is_file():
                shutil.copy(summary_path.parent / name, dest / name)
    for summary_path in sorted(out.glob("*/summary.json")):
        run_dir = summary_path.parent
        summary = json.loads(summary_path.read_text())
        by_env[summary["env"]].append(run_dir)
        by_agent[summary["env"]][summary["agent"]].append(run_dir)
        metrics = read_metrics(run_dir)
        summary["frames_to_threshold"] = frames_to_return(metrics, threshold, summary["final_window"])
        summary["late_rise"] = late_rise(metrics)
        if "time_collect" in metrics or "time_update" in metrics:  # older metrics.csv files lack them
            seconds[summary["agent"]] += training_seconds(metrics)
            threads[RunDir(run_dir).torch_threads()] += 1
        finals[(summary["env"], summary["agent"])].append(summary)
        if (summary["env"], summary["agent"]) not in configs and (run_dir / "config.json").is_file():
            configs[(summary["env"], summary["agent"])] = json.loads((run_dir / "config.json").read_text())
    lines = [f"# {out.name}", "", ("Final figures: mean over the episodes that ended in the last 20,480 environment "
                                   "frames of each run; mean ± std over seeds, and for the final return the mean "
                                   "with its 95% bootstrap interval over seeds."), ""]
    lines += [(f"Frames to return {threshold}: the first frame count at which the mean return over the "
               "trailing 20,480-frame window reaches it, mean over the seeds that got there (how many did)."), ""]
    lines += [("| env | agent | seeds | frames | final return | final return, 95% CI | final episode length | "
               f"final success rate | frames to return {threshold} |"),
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def fmt(values):
        values = [v for v in values if not math.isnan(v)]
        if not values:
            return "n/a"
        if len(values) == 1:
            return f"{values[0]:.3f}"
        return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"

    def ci(values):
        mean, low, high = bootstrap_ci([v for v in values if not math.isnan(v)])
        return f"{mean:.3f} [{low:.3f}, {high:.3f}]" if not math.isnan(mean) else "n/a"

    def reached(runs):
        hits = [r["frames_to_threshold"] for r in runs if r["frames_to_threshold"] is not None]
        mean = f"{statistics.mean(hits) / 1000:.0f}k" if hits else "never"
        return f"{mean} ({len(hits)}/{len(runs)})"

    def frames_of(runs):  # a cell whose runs ran different budgets says so: no verdict mixes them
        ran = sorted({int(r["frames"]) for r in runs})
        if len(ran) == 1:
            return str(ran[0])
        return "mixed: " + ", ".join(f"{sum(int(r['frames']) == f for r in runs)} at {f}" for f in ran)

    for (env, agent), runs in sorted(finals.items()):
        lines.append(
            f"| {env} | {agent} | {len(runs)} | {frames_of(runs)} | "
            f"{fmt([r['final_return'] for r in runs])} | {ci([r['final_return'] for r in runs])} | "
            f"{fmt([r['final_episode_length'] for r in runs])} | "
            f"{fmt([r['final_success_rate'] for r in runs])} | {reached(runs)} |"
        )
    lines.append("")
    lines += _seed_table(finals, climb_bound(threshold))
    envs = sorted({env for env, _ in finals})
    floors = _floors(floor, envs)
    if floors:
        lines += [("The dashed line on each task's panels is the uniform-random policy's mean return ("
                   f"{floor.name}): " + "; ".join(f"{env} {mean:.3f} over {n} episodes"
                                                        for env, (mean, n) in floors.items()) + "."), ""]
    # across tasks: IQM of the final return (stratified bootstrap over each task's seeds), and
    # the probability that an ELSLLM run beats a run of each other agent on a random task; both
    # over the tasks every agent has run, so that a task still under way compares no one
    agents = sorted({agent for _, agent in finals})
    shared = [e for e in envs if all((e, a) in finals for a in agents)]
    per_agent = {a: {e: np.array([r["final_return"] for r in finals[(e, a)]]) for e in shared} for a in agents}
    if len(shared) > 1:
        left_out = [e for e in envs if e not in shared]
        scope = (f"the {len(shared)} tasks every agent has run; left out, not yet run by every agent: "
                 f"{', '.join(left_out)}" if left_out else "every task")
        lines += [(f"Across tasks (final return; IQM: interquartile mean over all runs, 95% stratified bootstrap "
                   f"interval; over {scope}):"), "", "| agent | tasks | runs | IQM | 95% CI |",
                  "| --- | --- | --- | --- | --- |"]
        for a in agents:
            v, lo, hi = stratified_bootstrap_ci(per_agent[a], statistic=iqm)
            runs = sum(len(x) for x in per_agent[a].values())
            lines.append(f"| {a} | {len(shared)} | {runs} | {v:.3f} | [{lo:.3f}, {hi:.3f}] |")
        lines.append("")
    if "elsllm" in agents and len(shared) > 1:
        others = [a for a in agents if a != "elsllm"]
        if others:
            lines += [("Probability of improvement: P(an ELSLLM run's final return > a baseline run's) on a task "
                       f"drawn uniformly, runs within {PRACTICAL_MARGIN} of each other tying (a tie counts half; 95% "
                       "stratified bootstrap interval); 0.5 is level."), "",
                      "| ELSLLM over | P(improvement) | 95% CI |", "| --- | --- | --- |"]
            for a in others:
                p, lo, hi = probability_of_improvement(per_agent["elsllm"], per_agent[a], margin=PRACTICAL_MARGIN)
                lines.append(f"| {a} | {p:.2f} | [{lo:.2f}, {hi:.2f}] |")
            lines.append("")
    grid_runs = {env: by_agent[env] for env in envs}
    # the PPO-epoch axis: the iteration of a PPO agent's run (DTQN's iterations are collection rounds)
    per_iteration: dict[str, int] = {}
    for (env, agent), c in sorted(configs.items()):
        if agent != "dtqn":
            per_iteration.setdefault(env, int(c["num_envs"]) * int(c["rollout_len"]))
    frames = ", ".join(sorted({f"{min(r['frames'] for r in runs) // 1000}k" for runs in finals.values()}))
    plot_task_grid(grid_runs, out / "figure.png", title=f"{title or out.name}: {frames} frames per run",
                   frames_per_iteration=per_iteration, floors={e: mean for e, (mean, _) in floors.items()})
    lines += [cpu_time_line("CPU time of these runs", seconds, threads), "", "![all tasks](figure.png)", ""]
    if "RandomMaze" in grid_runs:  # the paper's Figure 5: reward as exp(R), episode length, success rate
        plot_metric_panels(grid_runs["RandomMaze"], out / "figure5_RandomMaze.png",
                           title=f"RandomMaze: {frames} frames per run (reward drawn as exp(R), as the paper does)",
                           frames_per_iteration=per_iteration.get("RandomMaze"))
        lines += ["![RandomMaze: reward, episode length, success rate](figure5_RandomMaze.png)", ""]
    for env, dirs in sorted(by_env.items()):
        png = out / f"curves_{path_safe(env)}.png"
        plot_runs(dirs, png, title=env)
        lines.append(f"![{env}]({png.name})")
    keys = ("settings", "env_options", "num_envs", "rollout_len", "epochs", "minibatches", "lr", "ent_coef",
            "ent_coef_final", "gae_lambda", "lm", "beta", "window")
    for env in envs:
        lines += ["", f"Configuration on {env} (each agent's first run; DTQN's own keys in its config.json):", "",
                  "| agent | " + " | ".join(keys) + " |", "| --- " * (len(keys) + 1) + "|"]
        for agent in agents:
            if (config := configs.get((env, agent))) is not None:
                lines.append(f"| {agent} | " + " | ".join(str(config.get(k, "")) for k in keys) + " |")
    (out / "README.md").write_text("\n".join(lines) + "\n")
    logger.info("wrote %s", out / "README.md")
    return out / "README.md"


def _seed_table(finals: dict[tuple[str, str], list[dict]], climb: float) -> list[str]:
    """The README's table of each seed's final return (where a cell's seeds split between
    solving and failing shows there, not in its mean), a seed's largest late rise or fall and
    whether the cell's curves have plateaued
    (:func:`~elsllm_rl.experiments.claims.curves`: a seed rising or falling by more than
    ``climb`` marks its cell *rising* or *falling*)."""
    lines = [("Each seed's final return (*seed: return*), and the cell's curves: *plateaued*, *rising* "
              "(the mean return of the last 20% of frames above the 20% before by more than "
              f"{PRACTICAL_MARGIN} and twice its standard error, or one seed's by more than {climb:g}) or "
              f"*falling* (the mean below by as much, or one seed's by more than {climb:g}: a policy that "
              "collapsed late); no final-return verdict is drawn on a rising or falling cell:"), "",
             "| env | agent | seeds | each seed's final return | mean late rise | largest either way (seed) | curves |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (env, agent), runs in sorted(finals.items()):
        runs = sorted(runs, key=lambda r: r["seed"])
        seeds = ", ".join(f"{r['seed']}: {r['final_return']:.3f}" for r in runs)
        known = [r for r in runs if not math.isnan(r["late_rise"])]
        rise = f"{statistics.mean(r['late_rise'] for r in known):+.3f}" if known else "n/a"
        top = max(known, key=lambda r: abs(r["late_rise"]), default=None)  # a late climb or a collapse
        largest = f"{top['late_rise']:+.3f} ({top['seed']})" if top else "n/a"
        cell = curves([r["late_rise"] for r in runs], climb=climb)
        lines.append(f"| {env} | {agent} | {len(runs)} | {seeds} | {rise} | {largest} | {cell} |")
    return [*lines, ""]


def _floors(path: pathlib.Path | None, envs: list[str]) -> dict[str, tuple[float, int]]:
    """``{task: (mean return, episodes)}`` of the random policy's JSON at ``path``, for
    the tasks of ``envs`` it has (empty without a path); a missing or unreadable file is
    an error that names it."""
    if path is None:
        return {}
    if not path.is_file():
        raise FileNotFoundError(f"study report: --floor {path}: no such file")
    try:
        table = json.loads(path.read_text())
        return {env: (statistics.mean(table[env]["returns"]), len(table[env]["returns"]))
                for env in envs if env in table}
    except (json.JSONDecodeError, KeyError, TypeError, statistics.StatisticsError) as err:
        raise ValueError(f"study report: --floor {path}: expected {{task: {{\"returns\": [numbers]}}}} "
                         f"({type(err).__name__}: {err})") from err
