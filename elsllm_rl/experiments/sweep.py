"""The tuning sweep: every agent tries the configurations of ``sweep.yaml`` on the same
tasks, budgets and seeds, and one rule picks each agent's choice."""
from __future__ import annotations

import csv
import json
import logging
import math
import pathlib
import shutil
import statistics
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass

import yaml

from elsllm_rl.agents import get_agent
from elsllm_rl.analysis import return_auc, training_seconds
from elsllm_rl.analysis.run_cost import cpu_time_line
from elsllm_rl.experiments.jobs import Job, finished_in, threads_per_job
from elsllm_rl.experiments.specs import MINIGRID
from elsllm_rl.run import RunDir, config_dir, read_metrics

__all__ = [
    "Choice",
    "apply_choices",
    "choose",
    "committed_copy",
    "incumbents",
    "load_grid",
    "report_sweep",
    "sweep_frames",
    "sweep_jobs",
    "sweep_runs",
]

logger = logging.getLogger(__name__)


def load_grid(path: str | pathlib.Path | None = None) -> dict:
    """``sweep.yaml`` (the shipped one by default), checked: the agents of one training loop
    (the PPO family; DTQN) try as many configurations each.

    Raises:
        ValueError: grids of one loop with different sizes.
    """
    path = pathlib.Path(path) if path is not None else config_dir() / "sweep.yaml"
    grid = yaml.safe_load(path.read_text())
    by_loop: dict[str, dict[str, int]] = defaultdict(dict)
    for agent, configs in grid["grids"].items():
        by_loop[get_agent(agent).loop][agent] = len(configs)
    for loop, sizes in by_loop.items():
        if len(set(sizes.values())) > 1:
            raise ValueError(f"sweep grid {path}: every {loop} agent must try as many configurations, got {sizes}")
    return grid


def sweep_frames(grid: dict, agent: str, task: str) -> int:
    """Frames of ``agent``'s sweep runs on ``task`` (its ``frames_scale`` applied)."""
    return int(grid["tasks"][task] * grid.get("frames_scale", {}).get(agent, 1.0))


def sweep_runs(grid: dict, agents: list[str], root: pathlib.Path) -> Iterator[tuple]:
    """``(agent, config name, task, seed, run_dir, overrides)`` of every run, agent by agent.

    Raises:
        ValueError: an agent without a grid in the sweep file.
    """
    for agent in agents:
        if agent not in grid["grids"]:
            raise ValueError(f"agent {agent!r} has no grid in the sweep file; grids: {', '.join(grid['grids'])}")
        for name, settings in grid["grids"][agent].items():
            for task in grid["tasks"]:
                for seed in grid["seeds"]:
                    overrides = [*grid.get("overrides", []), *(f"{k}={v}" for k, v in (settings or {}).items())]
                    yield agent, name, task, seed, pathlib.Path(root) / agent / name / f"{task}_s{seed}", overrides


def committed_copy(results: pathlib.Path, root: pathlib.Path, run_dir: pathlib.Path) -> pathlib.Path:
    """Where :func:`report_sweep` copies a run's files (committed, so a later session skips it)."""
    return pathlib.Path(results) / "runs" / pathlib.Path(run_dir).relative_to(root)


def sweep_jobs(
    agents: list[str],
    root: str | pathlib.Path,
    results: str | pathlib.Path,
    grid_path: str | pathlib.Path | None = None,
    parallel: int = 2,
) -> list[Job]:
    """The job of every sweep run not finished in ``root`` nor committed under ``results``."""
    grid = load_grid(grid_path)
    root, results = pathlib.Path(root), pathlib.Path(results)
    jobs = []
    for agent, _name, task, seed, run_dir, overrides in sweep_runs(grid, agents, root):
        frames = sweep_frames(grid, agent, task)
        # done here, or done in an earlier session and committed by `sweep report`
        if finished_in(frames, run_dir, committed_copy(results, root, run_dir)):
            continue
        jobs.append(
            Job(
                RunDir(run_dir),
                (
                    f"agent={agent}",
                    f"env={task}",
                    f"seed={seed}",
                    f"total_frames={frames}",
                    *threads_per_job(parallel),
                    *overrides,
                ),
            )
        )
    return jobs


@dataclass(frozen=True)
class Choice:
    """What the sweep's rule decided for one agent.

    Attributes:
        configuration: the agent's choice.
        best: the configuration with the largest mean AUC.
        incumbent: the choice before this sweep (``tuned.yaml``), if any.
        difference: ``best``'s mean AUC minus the incumbent's (0 without one).
        margin: the difference the rule asks for: twice the standard error of a difference
            of two configurations' mean AUC at the sweep's own seed noise.
        seed_sd: that noise: the standard deviation of one run's AUC around its task's mean
            for its configuration, pooled over every configuration and task of the agent.
    """

    configuration: str
    best: str
    incumbent: str | None
    difference: float
    margin: float
    seed_sd: float

    @property
    def changed(self) -> bool:
        return self.incumbent is not None and self.configuration != self.incumbent


def choose(aucs: dict[str, dict[str, list[float]]], incumbent: str | None = None) -> Choice:
    """The sweep's rule. ``aucs[configuration][task]``: each seed's area under the return curve.

    The best configuration (largest mean AUC over tasks and seeds) replaces the incumbent
    (the agent's choice before) only when it beats it by more than twice the standard error
    of the difference of two means at the sweep's own seed noise (the within-task spread of
    one run's AUC, pooled over the agent's configurations and tasks); a difference the seeds
    alone could make keeps the incumbent. Without an incumbent the best is chosen.

    Examples:
        >>> aucs = {"a": {"t": [0.40, 0.50]}, "b": {"t": [0.45, 0.55]}}
        >>> c = choose(aucs, incumbent="a")
        >>> c.best, c.configuration, round(c.difference, 2), round(c.margin, 3)
        ('b', 'a', 0.05, 0.141)
        >>> choose(aucs).configuration
        'b'
    """
    means = {name: statistics.mean(v for seeds in tasks.values() for v in seeds) for name, tasks in aucs.items()}
    best = max(means, key=means.get)
    squares, dof = 0.0, 0
    for tasks in aucs.values():
        for seeds in tasks.values():
            if len(seeds) > 1:
                m = statistics.mean(seeds)
                squares += sum((x - m) ** 2 for x in seeds)
                dof += len(seeds) - 1
    seed_sd = math.sqrt(squares / dof) if dof else math.nan
    runs = min(sum(len(seeds) for seeds in tasks.values()) for tasks in aucs.values())
    margin = 2 * seed_sd * math.sqrt(2 / runs) if dof else 0.0
    if incumbent is None or incumbent not in means:
        return Choice(best, best, None, 0.0, margin, seed_sd)
    difference = means[best] - means[incumbent]
    return Choice(best if difference > margin else incumbent, best, incumbent, difference, margin, seed_sd)


def incumbents(tuned_path: pathlib.Path, family: str) -> dict[str, str]:
    """Each agent's configuration in ``tuned_path`` for ``family`` (the choice a sweep is judged against)."""
    tuned = (yaml.safe_load(tuned_path.read_text()) or {}) if tuned_path.is_file() else {}
    out = {}
    for agent, entry in tuned.items():
        choice = (entry or {}).get(family) or {}
        if "configuration" in choice:
            out[agent] = choice["configuration"]
    return out


def apply_choices(chosen: dict, family: str, tuned_path: pathlib.Path) -> bool:
    """Writes each agent's choice into ``tuned_path`` (a ``tuned.yaml``) for the task ``family``;
    the file is left as it is (its comments with it) when no choice changed. Returns whether it
    was written."""
    tuned = (yaml.safe_load(tuned_path.read_text()) or {}) if tuned_path.is_file() else {}
    changed = False
    for agent, choice in chosen.items():
        entry = tuned.get(agent) or {}
        if "same_as" in entry:
            raise ValueError(f"{tuned_path}: {agent!r} takes another agent's choice (same_as); it was not swept")
        if entry.get(family) != choice:
            entry[family] = choice
            tuned[agent] = entry
            changed = True
    if not changed and tuned_path.is_file():
        logger.info("the choices of %s are those of %s already: left as it is", ", ".join(chosen) or "no agent",
                    tuned_path)
        return False
    header = ("# The tuning sweep's choice per agent and task family (written by recipes/study.py sweep\n"
              "# report --apply; a run takes its agent's entry for its env's family with settings=tuned).\n"
              "# Sweep: docs/results/sweep. `same_as: <agent>` takes that agent's entries; a family entry\n"
              "# `same_as: <family>` takes that family's choice, untuned there.\n")
    tuned_path.write_text(header + yaml.safe_dump(tuned, sort_keys=False))
    logger.info("applied the choices of %s to %s", ", ".join(chosen) or "no agent", tuned_path)
    return True


def report_sweep(
    root: str | pathlib.Path,
    out: str | pathlib.Path,
    grid_path: str | pathlib.Path | None = None,
    apply: str | pathlib.Path | None = None,
) -> dict:
    """Ranks each agent's configurations and writes ``out/README.md``, ``chosen.yaml``,
    ``sweep.csv`` and ``sweep.png``; copies each finished run's files under ``out/runs``.

    Each agent's choice, once every configuration of its grid has finished, follows
    :func:`choose`: the configuration with the largest mean area under the return curve
    over the sweep's tasks and seeds, where it beats the agent's choice before (in ``apply``,
    or the shipped ``tuned.yaml``) by more than the sweep's seed noise. With ``apply`` (a
    ``tuned.yaml``), the choices are written into it for the sweep's task family.

    Returns:
        ``{agent: {"configuration", "settings"}}``: the choices.
    """
    grid = load_grid(grid_path)
    root_arg, out_arg = root, out  # as given: the README's commands repeat them
    root, out = pathlib.Path(root), pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    agents = [a for a in grid["grids"] if (root / a).is_dir() or (out / "runs" / a).is_dir()]
    table: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    finals: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    seconds = defaultdict(float)
    threads: Counter = Counter()  # timed runs per torch thread count
    missing = []
    rows_csv = []
    for agent, name, task, seed, run_dir, _ in sweep_runs(grid, agents, root):
        frames = sweep_frames(grid, agent, task)
        dest = committed_copy(out, root, run_dir)
        if not finished_in(frames, run_dir):
            if not finished_in(frames, dest):  # not run here, nor committed by an earlier session
                missing.append(str(run_dir))
                continue
            run_dir = dest
        summary = run_dir / "summary.json"
        metrics = read_metrics(run_dir)
        auc = return_auc(metrics, frames)
        final = json.loads(summary.read_text())["final_return"]
        table[(agent, name)][task].append(auc)
        finals[(agent, name)][task].append(final)
        seconds[agent] += training_seconds(metrics)
        threads[RunDir(run_dir).torch_threads()] += 1
        rows_csv.append(
            {
                "agent": agent,
                "config": name,
                "task": task,
                "seed": seed,
                "frames": frames,
                "auc": f"{auc:.4f}",
                "final_return": f"{final:.4f}",
            }
        )
        if run_dir != dest:
            dest.mkdir(parents=True, exist_ok=True)
            for f in ("metrics.csv", "summary.json", "config.json"):
                if (run_dir / f).is_file():
                    shutil.copy(run_dir / f, dest / f)
    tasks = list(grid["tasks"])
    budget = ", ".join(f"{t} {grid['tasks'][t]:,} frames" for t in tasks)
    sizes = ", ".join(f"{a} {len(c)}" for a, c in grid["grids"].items())
    overlap = [t for t in tasks if t in MINIGRID]
    lines = [
        f"# Tuning sweep ({out.name})",
        "",
        (
            f"Each agent tries the configurations of its grid ({sizes}) in "
            f"`elsllm_rl/run/configs/sweep.yaml` on {budget} "
            f"(DTQN: x{grid.get('frames_scale', {}).get('dtqn', 1.0)} of the frames), seeds {grid['seeds']}, "
            "symbolic view. Rule: the configuration with the largest mean area "
            "under the return curve (AUC: the frame-weighted mean return over the run, `return_auc`) over the tasks "
            "and seeds is the best; it becomes the agent's choice by the rule below the table. Cells: mean AUC "
            "over seeds (each seed's), and the mean final return (last 20,480 frames)."
        ),
        "",
        "| agent | configuration | "
        + " | ".join(f"{t} AUC" for t in tasks)
        + " | mean AUC | "
        + " | ".join(f"{t} final" for t in tasks)
        + " | chosen |",
        "| --- | --- | "
        + " | ".join("---" for _ in tasks)
        + " | --- | "
        + " | ".join("---" for _ in tasks)
        + " | --- |",
    ]
    chosen = {}
    decisions: dict[str, Choice] = {}
    family = grid.get("family", "minigrid")
    before = incumbents(pathlib.Path(apply) if apply else config_dir() / "tuned.yaml", family)
    for agent in agents:
        complete = {
            name: statistics.mean(v for t in tasks for v in table[(agent, name)][t])
            for name in grid["grids"][agent]
            if all(len(table[(agent, name)][t]) == len(grid["seeds"]) for t in tasks)
        }
        best = None
        if len(complete) == len(grid["grids"][agent]):
            decisions[agent] = choose({name: dict(table[(agent, name)]) for name in complete}, before.get(agent))
            best = decisions[agent].configuration
            chosen[agent] = {"configuration": best, "settings": grid["grids"][agent][best] or {}}
        for name in grid["grids"][agent]:
            cells = []
            for t in tasks:
                v = table[(agent, name)][t]
                cells.append(f"{statistics.mean(v):.3f} ({', '.join(f'{x:.2f}' for x in v)})" if v else "—")
            fin = [
                f"{statistics.mean(finals[(agent, name)][t]):.3f}" if finals[(agent, name)][t] else "—" for t in tasks
            ]
            mean = f"{complete[name]:.3f}" if name in complete else "—"
            mark = "**chosen**" if name == best else ""
            lines.append(
                f"| {agent} | {name} | " + " | ".join(cells) + f" | {mean} | " + " | ".join(fin) + f" | {mark} |"
            )
    if decisions:
        lines += [
            "",
            (
                "The rule against the choice before this sweep (the incumbent, `tuned.yaml`): the best "
                "configuration replaces it only when its mean AUC is higher by more than twice the standard "
                "error of a difference of two means at the sweep's own seed noise (one run's AUC around its "
                "task's mean, pooled over the agent's configurations and tasks); otherwise the incumbent is "
                "kept. With two seeds on two tasks that margin is large: the sweep separates configurations "
                "only when they differ by that much."
            ),
            "",
            "| agent | best | incumbent | best minus incumbent | margin (2 SE) | seed sd of one run's AUC | choice |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for agent, d in decisions.items():
            verdict = (
                "the best (no incumbent)"
                if d.incumbent is None
                else "the best, adopted"
                if d.changed
                else "the incumbent, kept"
                if d.best != d.incumbent
                else "the incumbent, also the best"
            )
            lines.append(
                f"| {agent} | {d.best} | {d.incumbent or '—'} | {d.difference:+.3f} | {d.margin:.3f} | "
                f"{d.seed_sd:.3f} | {d.configuration}: {verdict} |"
            )
    lines += ["", cpu_time_line("CPU time of the finished runs", seconds, threads)]
    if overlap:
        lines += ["", (f"The sweep's tasks ({', '.join(overlap)}) are also test tasks of Figure 6: every agent is "
                       "tuned on them alike, and its results there are not out-of-sample.")]
    if missing:
        waiting = sorted({pathlib.Path(m).relative_to(root).parts[0] for m in missing})
        lines += ["", (f"Not finished yet ({len(missing)} runs, of {', '.join(waiting)}): an agent without a complete "
                       "grid gets no new choice here and keeps its incumbent in `tuned.yaml`.")]
    lines += ["", "![AUC per configuration](sweep.png)"]
    lines += [
        "",
        "Commands:",
        "",
        "```",
        ".venv/bin/python recipes/study.py sweep run --agents " + " ".join(agents) + f" --root {root_arg} --jobs 2",
        f".venv/bin/python recipes/study.py sweep report --root {root_arg} --out {out_arg}",
        "```",
    ]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    (out / "chosen.yaml").write_text(yaml.safe_dump(chosen, sort_keys=False))
    if apply:
        apply_choices(chosen, grid.get("family", "minigrid"), pathlib.Path(apply))
    with (out / "sweep.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["agent", "config", "task", "seed", "frames", "auc", "final_return"])
        writer.writeheader()
        writer.writerows(rows_csv)
    if rows_csv:
        from elsllm_rl.analysis.figures import plot_sweep

        plot_sweep(rows_csv, out / "sweep.png", title=f"Tuning sweep: {budget}, seeds {grid['seeds']}")
    logger.info("\n".join(lines))
    return chosen
