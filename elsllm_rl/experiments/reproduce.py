"""The paper's experiments end to end: the runs of a budget through the job pool, each
experiment's study report, Table 2's value errors, the random policy's floor, and REPORT.md."""
from __future__ import annotations

import json
import logging
import pathlib

import torch

from elsllm_rl.analysis.run_evaluation import evaluate_run
from elsllm_rl.analysis.statistics import pool_value_errors
from elsllm_rl.experiments.jobs import Job, finished_in, run_jobs
from elsllm_rl.experiments.plan import RESULTS, run_clock, run_overrides, tuned_agents
from elsllm_rl.experiments.report import evaluated_at, write_report
from elsllm_rl.experiments.schedule import fit_in_hours
from elsllm_rl.experiments.selection import Selection
from elsllm_rl.experiments.specs import (
    BUDGETS,
    DERIVED,
    EXPERIMENTS,
    PAPER_CLAIMS,
    RANDOM_EPISODES,
    RANDOM_SEED,
    TABLE2_AGENTS,
    experiments_run,
    seeds_for,
    task_seeds,
)
from elsllm_rl.experiments.study import grid_jobs, report_study
from elsllm_rl.run import RunDir, check_overrides
from elsllm_rl.run.run_dir import path_safe

__all__ = ["experiment_jobs", "folders", "jobs_within", "random_policy_returns", "report_experiments", "reproduce",
           "resolve_only", "value_error_table"]

logger = logging.getLogger(__name__)


def resolve_only(only: str | list[str]) -> list[str]:
    """The experiments ``--only`` names (comma-separated or a list), checked.

    Raises:
        ValueError: an unknown name, with the accepted ones.

    Examples:
        >>> resolve_only("fig6, table1")
        ['fig6', 'table1']
    """
    names = [s.strip() for s in (only.split(",") if isinstance(only, str) else only) if s.strip()]
    unknown = [s for s in names if s not in EXPERIMENTS and s not in DERIVED]
    if unknown:
        raise ValueError(f"unknown experiment(s) {', '.join(unknown)}; accepted: "
                         f"{', '.join(sorted([*EXPERIMENTS, *DERIVED]))}")
    return names


def experiment_jobs(budget: str, only: list[str], root: pathlib.Path, out: pathlib.Path, parallel: int,
                    extra: list[str] = (), selection: Selection | None = None) -> list[Job]:
    """Every experiment's runs still to do, in task order (a task's agents and seeds, DTQN's
    slower runs among them, before the next task's, so the blocks finish one after another
    and can be committed as they do), skipping runs finished in ``root`` or committed
    under ``out`` by an earlier report; with a ``selection``, only its cells. Every agent
    runs at its tuned settings where the sweep has chosen them; the paper's budgets take
    the GPU where there is one.

    Raises:
        ValueError: an unknown budget, or a selection that names an agent or a task none of
            the experiments runs.
    """
    if budget not in BUDGETS:
        raise ValueError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    selection = selection or Selection()
    selection.check(budget, only)
    tuned = tuned_agents()
    jobs = []
    for name in experiments_run(only):
        exp = EXPERIMENTS[name]
        for env in exp.envs[budget]:
            for seed in range(task_seeds(budget, name, env)):
                for agent in (a for a in exp.agents if seed < len(seeds_for(budget, name, env, a))
                              and selection.keeps(a, env, seed)):
                    jobs += grid_jobs([env], [agent], [seed], exp.frames_for(env, budget, agent), root / name,
                                      run_overrides(budget, name, agent, tuned, extra), parallel, results=out / name)
    return jobs


def jobs_within(jobs: list[Job], parallel: int, hours: float,
                results: str | pathlib.Path = RESULTS) -> tuple[list[Job], list[str]]:
    """The ``jobs`` that ``parallel`` at a time finish within ``hours`` by the dry run's clock
    (:func:`~elsllm_rl.experiments.plan.run_clock` of the runs committed under ``results``;
    a run under way counts the frames it has left: it resumes from its checkpoint), in their
    order; a job that would end later is left for a later call
    (:func:`~elsllm_rl.experiments.schedule.fit_in_hours`). For a machine held a fixed time
    whose run directories do not outlive it: a run cut off there is lost.

    Returns:
        The jobs to start, and lines saying what starts (with its expected end) and what waits.

    Raises:
        ValueError: ``hours`` not above 0.
    """
    clock = run_clock(results)
    configs = {job.run.path: check_overrides(list(job.overrides)) for job in jobs}  # agent, env, frames, view

    def seconds(job: Job) -> float:
        cfg = configs[job.run.path]
        return clock.seconds(cfg["agent"], cfg["env"], (cfg.get("env_options") or {}).get("obs_mode"),
                             cfg["total_frames"], job.run.frames_done())

    fit = fit_in_hours(jobs, seconds, parallel, hours)
    lines = [f"within {hours:g} hours at --jobs {parallel} (the committed runs' frames/s; a slower machine "
             f"needs a margin): {len(fit.kept)} of {len(jobs)} runs start, {len(fit.left)} wait for a later call"]
    lines += [f"  {job.describe(f'ends at about {end:.1f} h')}" for job, end in zip(fit.kept, fit.ends)]
    waiting: dict[tuple[str, float], list[str]] = {}  # a cell's waiting seeds on one line
    for job in fit.left:
        cfg = configs[job.run.path]
        cell = job.run.path.parent / f"{cfg['agent']}_{path_safe(cfg['env'])}"
        waiting.setdefault((str(cell), round(seconds(job) / 3600, 1)), []).append(str(cfg["seed"]))
    lines += [f"  wait  {cell} seeds {', '.join(seeds)} ({h:.1f} h each)" for (cell, h), seeds in waiting.items()]
    return fit.kept, lines


def value_error_table(budget: str, root: pathlib.Path, out: pathlib.Path, episodes: int) -> dict:
    """Table 2: every finished Unlock run of fig6 (each agent's seeds, trained the full
    budget) evaluated with sampled actions for the critic's value error
    (:func:`~elsllm_rl.analysis.run_evaluation.evaluate_run`), one JSON per run under
    ``out/table2``, then each agent's seeds pooled into one MSE with a bootstrap interval
    stratified by seed (``out/table2/value_error.json``).

    A run already evaluated there (same frames) is not evaluated again, and a committed
    evaluation whose checkpoint this machine lacks (run directories stay out of git) still
    counts: the table is rebuilt from ``out/table2``, so a report on another machine loses
    nothing; an evaluation of a run shorter than the plan's frames is kept there and left out.
    Returns the table."""
    frames = EXPERIMENTS["fig6"].frames_for("Unlock", budget)
    target_dir = out / "table2"
    target_dir.mkdir(parents=True, exist_ok=True)
    table = {}
    for agent in TABLE2_AGENTS:
        for run_dir in sorted((root / "fig6").glob(f"{agent}_Unlock_s*")):
            run = RunDir(run_dir)
            target = target_dir / f"{run_dir.name}.json"
            if not run.has_checkpoint() or not finished_in(frames, run):
                continue
            done = json.loads(target.read_text()) if target.is_file() else {}
            if done.get("frames") == run.summary().get("frames") and "episode_mse" in (done.get("value_error") or {}):
                continue  # evaluated already, with the per-episode errors the pooling needs
            logger.info("Table 2: the value error of %s over %d sampled episodes", run_dir, episodes)
            figures = evaluate_run(run_dir, episodes, sample=True, value_error=True)
            target.write_text(json.dumps(figures, indent=2) + "\n")
        evaluated = {}
        for path in sorted(target_dir.glob(f"{agent}_Unlock_s*.json")):
            figures = json.loads(path.read_text())
            # a run evaluated at fewer frames than the plan's (Unlock's before its budget doubled) is not pooled
            if "episode_mse" in (figures.get("value_error") or {}) and evaluated_at(figures, frames):
                evaluated[int(figures["seed"])] = figures
        if evaluated:
            seeds = sorted(evaluated)
            pooled = pool_value_errors([evaluated[s]["value_error"] for s in seeds])
            table[agent] = {**pooled, "seeds": seeds, "frames": min(evaluated[s]["frames"] for s in seeds),
                            "per_seed": {str(s): evaluated[s]["value_error"]["mse"] for s in seeds}}
    (target_dir / "value_error.json").write_text(json.dumps(table, indent=2) + "\n")
    return table


def random_policy_returns(envs: list[str], path: pathlib.Path, episodes: int) -> dict[str, list[float]]:
    """The episode returns of the uniform-random policy on each of ``envs``: the floor that
    tells a run that learned something from one that has not, far short of the paper's
    budget. Kept in the JSON at ``path``; a task already there at this episode count is not
    played again, so a report on another machine reads the committed numbers."""
    from torchrl.envs.utils import RandomPolicy

    from elsllm_rl.envs import make_env
    from elsllm_rl.evaluation import envs_for_episodes, run_episodes

    table = json.loads(path.read_text()) if path.is_file() else {}
    for env_id in envs:
        if table.get(env_id, {}).get("episodes") == episodes:
            continue
        num_envs = envs_for_episodes(episodes, 16)
        logger.info("the random policy on %s: %d episodes", env_id, episodes)
        env = make_env(env_id, num_envs=num_envs, seed=RANDOM_SEED, token=False)
        try:
            with torch.random.fork_rng():  # the policy draws from torch's generator: seeded, the same episodes
                torch.manual_seed(RANDOM_SEED)
                played = run_episodes(env, RandomPolicy(env.action_spec), episodes, greedy=False)
        finally:
            env.close()
        table[env_id] = {"episodes": episodes, "seed": RANDOM_SEED,
                         "returns": [round(float(x), 6) for x in played["episode_return"]]}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(table, indent=1) + "\n")  # task by task: a stop keeps those played
    return {env_id: table[env_id]["returns"] for env_id in envs}


def report_experiments(budget: str, only: list[str], root: pathlib.Path, out: pathlib.Path,
                       episodes: int | None = None, report: pathlib.Path | None = None) -> pathlib.Path:
    """Every named experiment's study report (its figure's title says the budget), Table 2's
    value errors, Figure 7's random-policy floor, then REPORT.md at ``report`` (default
    ``out/REPORT.md``). Returns REPORT.md's path."""
    floor = out / "fig7" / "random_policy.json"
    if "fig7" in only:  # before fig7's figure, which draws it
        random_policy_returns(EXPERIMENTS["fig7"].envs[budget], floor, RANDOM_EPISODES[budget])
    for name in experiments_run(only):
        if any((root / name).glob("*/summary.json")) or any((out / name).glob("*/summary.json")):
            # the figure's title says the budget (Figure 7's cpu budget is 1/500 of the paper's frames)
            report_study(root / name, out / name, threshold=EXPERIMENTS[name].threshold,
                         title=f"{EXPERIMENTS[name].title}, {budget} budget", floor=floor if name == "fig7" else None)
    if "table2" in only:
        value_error_table(budget, root, out, episodes or (2 if budget == "smoke" else 100))
    return write_report(budget, out, only, report)


def folders(budget: str, root: str | pathlib.Path | None = None,
            out: str | pathlib.Path | None = None) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path | None]:
    """``(root, out, report)``: where the runs, the results and REPORT.md go at ``budget``.

    Defaults: runs in ``runs/reproduce_<budget>``, results in ``docs/results/reproduce_<budget>``
    and the verdicts in ``docs/results/REPORT.md``; the smoke budget, and any explicit
    ``out``, keep their REPORT.md in ``out`` (``report`` is then ``None``).

    Examples:
        >>> [str(p) for p in folders("cpu")]
        ['runs/reproduce_cpu', 'docs/results/reproduce_cpu', 'docs/results/REPORT.md']
    """
    root = pathlib.Path(root or pathlib.Path("runs") / f"reproduce_{budget}")
    report = None if budget == "smoke" or out else RESULTS / "REPORT.md"
    out = pathlib.Path(out or (root / "results" if budget == "smoke" else RESULTS / f"reproduce_{budget}"))
    return root, out, report


def reproduce(budget: str, only: list[str] = PAPER_CLAIMS, root: pathlib.Path | None = None,
              out: pathlib.Path | None = None, parallel: int = 2, extra: list[str] = (), report_only: bool = False,
              episodes: int | None = None, in_process: bool = False, hours: float | None = None,
              selection: Selection | None = None) -> int:
    """Runs (resumably) and reports the named experiments at ``budget``; returns the exit
    code. Folders: :func:`folders`; ``in_process``: see :func:`~elsllm_rl.experiments.jobs.run_jobs`;
    ``hours``: start only the runs that end within it (:func:`jobs_within`); ``selection``:
    start only its cells' runs (the report still reads every run). A malformed or unknown
    override in ``extra``, ``hours`` not above 0, or a selection naming an agent or a task
    no experiment runs, raises ``ValueError`` before anything runs."""
    check_overrides(extra)
    if report_only and extra:
        logger.warning("--report-only trains nothing: the run overrides %s are not used", " ".join(extra))
    root, out, report = folders(budget, root, out)
    if not report_only:
        jobs = experiment_jobs(budget, only, root, out, parallel, list(extra), selection)
        if selection:
            logger.info("the selection (%s) starts %d run(s)", selection, len(jobs))
        if hours is not None:
            jobs, lines = jobs_within(jobs, parallel, hours)
            logger.info("\n".join(lines))
        code = run_jobs(jobs, parallel, tag="reproduce", in_process=in_process)
        if code:
            logger.error("a run failed (exit code %d); its study.log says why", code)
            return code
    report_experiments(budget, only, root, out, episodes, report)
    return 0
