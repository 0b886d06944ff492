"""Run a grid of training runs (agents x envs x seeds) and report them under docs/results/.

Runs one ``recipes/train.py`` process after another; a finished run (its summary.json
covers the budget) is skipped and a stopped one resumes from its checkpoint, so the study
can be stopped and restarted at will. ``--jobs 2`` runs two at a time with one torch thread
each (their output goes to study.log in each run directory).

    .venv/bin/python recipes/study.py run --envs Unlock RedBlueDoors-6x6 \\
        --agents elsllm ppo lstm_ppo helm --seeds 0 1 2 --total-frames 300000 \\
        --root runs/minigrid_300k -- "env_options={obs_mode: symbolic}"
    .venv/bin/python recipes/study.py report --root runs/minigrid_300k --out docs/results/minigrid_300k

``report`` copies each run's metrics.csv, summary.json and config.json, draws one curve
PNG per env (mean and min-max band over seeds) and writes a table of the final-window
figures (mean ± std over seeds) to README.md in the output folder. The table covers every
run in the output folder, those copied there by earlier reports included, so a study spread
over sessions (or clones) reports all its committed runs; ``run --results OUT`` skips them.

``sweep run`` runs the tuning grid of recipes/configs/sweep.yaml (each agent's
configurations x tasks x seeds, the same budget for all; resumable like ``run``) and
``sweep report`` ranks each agent's configurations by the mean area under the return
curve over tasks and seeds, writes the table, the chosen settings (chosen.yaml) and the
sweep's CPU-hours:

    .venv/bin/python recipes/study.py sweep run --agents ppo elsllm --root runs/sweep --jobs 2
    .venv/bin/python recipes/study.py sweep report --root runs/sweep --out docs/results/sweep
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import pathlib
import shutil
import statistics
import subprocess
import sys
from collections import defaultdict

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _threads_per_job(jobs: int) -> list[str]:
    """The ``threads=`` override of each run when ``jobs`` share the cores (none for one job)."""
    from elsllm_rl.training.threads import available_cores

    return [f"threads={max(1, available_cores() // jobs)}"] if jobs > 1 else []


def _run_dir(root: pathlib.Path, agent: str, env: str, seed: int) -> pathlib.Path:
    return root / f"{agent}_{env.replace('/', '-').replace(':', '-')}_s{seed}"


def grid_commands(args) -> list[tuple[pathlib.Path, list[str]]]:
    """The train.py command of every run still to do, in grid order (env, seed, agent)."""
    root = pathlib.Path(args.root)
    todo = []
    threads = _threads_per_job(args.jobs)
    for env in args.envs:
        for seed in args.seeds:
            for agent in args.agents:
                run_dir = _run_dir(root, agent, env, seed)
                # done here, or done in an earlier session and its files committed by `report`
                committed = pathlib.Path(args.results) / run_dir.name if args.results else None
                if _finished(run_dir, args.total_frames) or (committed and _finished(committed, args.total_frames)):
                    print(f"[study] done already: {run_dir}", flush=True)
                    continue
                where = f"resume={run_dir}" if (run_dir / "checkpoint.pt").is_file() else f"run_dir={run_dir}"
                cmd = [
                    sys.executable, str(ROOT / "recipes" / "train.py"), f"agent={agent}", f"env={env}", f"seed={seed}",
                    f"total_frames={args.total_frames}", where, "progress=false", *threads, *args.overrides,
                ]
                todo.append((run_dir, cmd))
    return todo


def _say(line: str) -> None:
    """Prints one line in one write: print() writes the text and its newline apart, so the
    pool's threads ran their lines together."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _cpu_time_line(what: str, seconds: dict[str, float]) -> str:
    """One sentence: training hours per agent and in all (``training_seconds``)."""
    from elsllm_rl.analysis.run_cost import STALL_FACTOR

    k = f"{STALL_FACTOR:g}x"
    return (f"{what} (their collection and update time, one torch thread each, two runs at a time on 2 cores; "
            f"an iteration over {k} its run's median, such as a pause, counts at {k}): "
            + ", ".join(f"{a} {s / 3600:.1f} h" for a, s in seconds.items())
            + f"; total {sum(seconds.values()) / 3600:.1f} CPU-hours.")


def _train_one(item: tuple[pathlib.Path, list[str]], tag: str, to_log: bool) -> int:
    """Runs one train.py command (its output to the run's study.log when ``to_log``)."""
    run_dir, cmd = item
    _say(f"[{tag}] " + " ".join(cmd))
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "study.log", "a") as log:
        out = {"stdout": log, "stderr": subprocess.STDOUT} if to_log else {}
        code = subprocess.call(cmd, cwd=ROOT, **out)
    _say(f"[{tag}] {'finished' if code == 0 else f'FAILED (exit code {code})'}: {run_dir}")
    return code


def run_commands(todo: list[tuple[pathlib.Path, list[str]]], jobs: int, tag: str = "study") -> int:
    """Runs train.py commands in order, ``jobs`` at a time; one job stops at the first
    failure, several run the rest and return the largest exit code."""
    if jobs < 1:
        raise SystemExit(f"--jobs must be at least 1, got {jobs}")

    def one(item) -> int:
        # one job prints to the terminal; several would interleave, so each logs to its run
        return _train_one(item, tag, to_log=jobs > 1)

    if jobs == 1:
        for item in todo:
            if code := one(item):
                return code
        return 0
    with concurrent.futures.ThreadPoolExecutor(jobs) as pool:
        codes = list(pool.map(one, todo))
    return max(codes, default=0)


def run(args) -> int:
    """Run the grid, ``args.jobs`` train.py processes at a time (each with cores/jobs threads)."""
    return run_commands(grid_commands(args), args.jobs)


def report(args) -> int:
    sys.path.insert(0, str(ROOT))
    from elsllm_rl.analysis import frames_to_return, training_seconds
    from elsllm_rl.run import plot_runs, read_metrics
    from elsllm_rl.analysis.aggregate import (
        iqm,
        probability_of_improvement,
        stratified_bootstrap_ci,
    )
    from elsllm_rl.analysis.figures import plot_metric_panels, plot_task_grid
    from elsllm_rl.analysis.statistics import bootstrap_ci

    root, out = pathlib.Path(args.root), pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    by_env: dict[str, list[pathlib.Path]] = defaultdict(list)
    by_agent: dict[str, dict[str, list[pathlib.Path]]] = defaultdict(lambda: defaultdict(list))
    finals: dict[tuple[str, str], list[dict]] = defaultdict(list)
    configs: dict[tuple[str, str], dict] = {}  # the first run's config of each (env, agent)
    seconds: dict[str, float] = defaultdict(float)  # training time per agent
    # the finished runs of ROOT join those committed in OUT by earlier reports (an earlier
    # session's runs, whose run directories may be gone): the tables cover the folder
    for summary_path in sorted(root.glob("*/summary.json")):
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
        summary["frames_to_threshold"] = frames_to_return(metrics, args.threshold, summary["final_window"])
        if "time_collect" in metrics or "time_update" in metrics:  # older metrics.csv files lack them
            seconds[summary["agent"]] += training_seconds(metrics)
        finals[(summary["env"], summary["agent"])].append(summary)
        if (summary["env"], summary["agent"]) not in configs and (run_dir / "config.json").is_file():
            configs[(summary["env"], summary["agent"])] = json.loads((run_dir / "config.json").read_text())
    lines = [f"# {out.name}", "", ("Final figures: mean over the episodes that ended in the last 20,480 environment "
                                   "frames of each run; mean ± std over seeds, and for the final return the mean "
                                   "with its 95% bootstrap interval over seeds."), ""]
    lines += [(f"Frames to return {args.threshold}: the first frame count at which the mean return over the "
               "trailing 20,480-frame window reaches it, mean over the seeds that got there (how many did)."), ""]
    lines += [("| env | agent | seeds | frames | final return | final return, 95% CI | final episode length | "
               f"final success rate | frames to return {args.threshold} |"),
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

    for (env, agent), runs in sorted(finals.items()):
        lines.append(
            f"| {env} | {agent} | {len(runs)} | {min(r['frames'] for r in runs)} | "
            f"{fmt([r['final_return'] for r in runs])} | {ci([r['final_return'] for r in runs])} | "
            f"{fmt([r['final_episode_length'] for r in runs])} | "
            f"{fmt([r['final_success_rate'] for r in runs])} | {reached(runs)} |"
        )
    lines.append("")
    envs = sorted({env for env, _ in finals})
    floors = _floors(args.floor, envs)
    if floors:
        lines += [("The dashed line on each task's panels is the uniform-random policy's mean return ("
                   f"{args.floor.name}): " + "; ".join(f"{env} {mean:.3f} over {n} episodes"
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
                       "drawn uniformly, ties half (95% stratified bootstrap interval); 0.5 is level."), "",
                      "| ELSLLM over | P(improvement) | 95% CI |", "| --- | --- | --- |"]
            for a in others:
                p, lo, hi = probability_of_improvement(per_agent["elsllm"], per_agent[a])
                lines.append(f"| {a} | {p:.2f} | [{lo:.2f}, {hi:.2f}] |")
            lines.append("")
    grid_runs = {env: by_agent[env] for env in envs}
    # the PPO-epoch axis: the iteration of a PPO agent's run (DTQN's iterations are collection rounds)
    per_iteration: dict[str, int] = {}
    for (env, agent), c in sorted(configs.items()):
        if agent != "dtqn":
            per_iteration.setdefault(env, int(c["num_envs"]) * int(c["rollout_len"]))
    frames = ", ".join(sorted({f"{min(r['frames'] for r in runs) // 1000}k" for runs in finals.values()}))
    plot_task_grid(grid_runs, out / "figure.png", title=f"{args.title or out.name}: {frames} frames per run",
                   frames_per_iteration=per_iteration, floors={e: mean for e, (mean, _) in floors.items()})
    lines += [_cpu_time_line("CPU time of these runs", seconds), "", "![all tasks](figure.png)", ""]
    if "RandomMaze" in grid_runs:  # the seed's Figure 5: reward as exp(R), episode length, success rate
        plot_metric_panels(grid_runs["RandomMaze"], out / "figure5_RandomMaze.png",
                           title=f"RandomMaze: {frames} frames per run (reward drawn as exp(R), as the seed does)",
                           frames_per_iteration=per_iteration.get("RandomMaze"))
        lines += ["![RandomMaze: reward, episode length, success rate](figure5_RandomMaze.png)", ""]
    for env, dirs in sorted(by_env.items()):
        png = out / f"curves_{env.replace('/', '-').replace(':', '-')}.png"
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
    print(f"wrote {out / 'README.md'}")
    return 0


def _floors(path: pathlib.Path | None, envs: list[str]) -> dict[str, tuple[float, int]]:
    """``{task: (mean return, episodes)}`` of the random policy's JSON at ``path``, for
    the tasks of ``envs`` it has (empty without a path); a missing or unreadable file is
    an error that names it."""
    if path is None:
        return {}
    if not path.is_file():
        raise SystemExit(f"study report: --floor {path}: no such file")
    try:
        table = json.loads(path.read_text())
        return {env: (statistics.mean(table[env]["returns"]), len(table[env]["returns"]))
                for env in envs if env in table}
    except (json.JSONDecodeError, KeyError, TypeError, statistics.StatisticsError) as err:
        raise SystemExit(f"study report: --floor {path}: expected {{task: {{\"returns\": [numbers]}}}} "
                         f"({type(err).__name__}: {err})") from err


# ---------------------------------------------------------------------- the tuning sweep
def load_grid(path: pathlib.Path) -> dict:
    """recipes/configs/sweep.yaml, checked: the agents of one training loop (the PPO family;
    DTQN) try as many configurations each."""
    import yaml

    from elsllm_rl.agents import get_agent

    grid = yaml.safe_load(pathlib.Path(path).read_text())
    by_loop: dict[str, dict[str, int]] = defaultdict(dict)
    for agent, configs in grid["grids"].items():
        by_loop[get_agent(agent).loop][agent] = len(configs)
    for loop, sizes in by_loop.items():
        if len(set(sizes.values())) > 1:
            raise SystemExit(f"sweep grid {path}: every {loop} agent must try as many configurations, got {sizes}")
    return grid


def _sweep_frames(grid: dict, agent: str, task: str) -> int:
    return int(grid["tasks"][task] * grid.get("frames_scale", {}).get(agent, 1.0))


def _sweep_runs(grid: dict, agents: list[str], root: pathlib.Path):
    """``(agent, config name, task, seed, run_dir, overrides)`` of every run, agent by agent."""
    for agent in agents:
        if agent not in grid["grids"]:
            raise SystemExit(f"agent {agent!r} has no grid in the sweep file; grids: {', '.join(grid['grids'])}")
        for name, settings in grid["grids"][agent].items():
            for task in grid["tasks"]:
                for seed in grid["seeds"]:
                    overrides = [*grid.get("overrides", []), *(f"{k}={v}" for k, v in (settings or {}).items())]
                    yield agent, name, task, seed, root / agent / name / f"{task}_s{seed}", overrides


def _finished(run_dir: pathlib.Path, frames: int) -> bool:
    summary = run_dir / "summary.json"
    return summary.is_file() and json.loads(summary.read_text()).get("frames", 0) >= frames


def _committed(results: pathlib.Path, root: pathlib.Path, run_dir: pathlib.Path) -> pathlib.Path:
    """Where ``sweep report`` copies a run's files (committed, so a later session skips it)."""
    return results / "runs" / run_dir.relative_to(root)


def sweep_run(args) -> int:
    grid = load_grid(args.grid)
    root = pathlib.Path(args.root)
    threads = _threads_per_job(args.jobs)
    todo = []
    results = pathlib.Path(args.results)
    for agent, _name, task, seed, run_dir, overrides in _sweep_runs(grid, args.agents, root):
        frames = _sweep_frames(grid, agent, task)
        # done here, or done in an earlier session and committed by `sweep report`
        if _finished(run_dir, frames) or _finished(_committed(results, root, run_dir), frames):
            continue
        where = f"resume={run_dir}" if (run_dir / "checkpoint.pt").is_file() else f"run_dir={run_dir}"
        todo.append((run_dir, [sys.executable, str(ROOT / "recipes" / "train.py"), f"agent={agent}", f"env={task}",
                               f"seed={seed}", f"total_frames={frames}", where, "progress=false", *threads,
                               *overrides]))
    print(f"[sweep] {len(todo)} runs to do", flush=True)
    args.jobs = max(1, args.jobs)

    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        codes = list(pool.map(lambda item: _train_one(item, "sweep", to_log=True), todo))
    return max(codes, default=0)


def sweep_report(args) -> int:
    sys.path.insert(0, str(ROOT))
    import yaml

    from elsllm_rl.analysis import return_auc, training_seconds
    from elsllm_rl.run import read_metrics

    grid = load_grid(args.grid)
    root, out = pathlib.Path(args.root), pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    agents = [a for a in grid["grids"] if (root / a).is_dir() or (out / "runs" / a).is_dir()]
    table: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    finals: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    seconds = defaultdict(float)
    missing = []
    rows_csv = []
    for agent, name, task, seed, run_dir, _ in _sweep_runs(grid, agents, root):
        frames = _sweep_frames(grid, agent, task)
        dest = _committed(out, root, run_dir)
        if not _finished(run_dir, frames):
            if not _finished(dest, frames):  # not run here, nor committed by an earlier session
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
        rows_csv.append({"agent": agent, "config": name, "task": task, "seed": seed, "frames": frames,
                         "auc": f"{auc:.4f}", "final_return": f"{final:.4f}"})
        if run_dir != dest:
            dest.mkdir(parents=True, exist_ok=True)
            for f in ("metrics.csv", "summary.json", "config.json"):
                if (run_dir / f).is_file():
                    shutil.copy(run_dir / f, dest / f)
    tasks = list(grid["tasks"])
    budget = ", ".join(f"{t} {grid['tasks'][t]:,} frames" for t in tasks)
    lines = [f"# Tuning sweep ({out.name})", "",
             (f"Each agent tries {len(next(iter(grid['grids'].values())))} configurations of "
             f"`recipes/configs/sweep.yaml` on {budget} (DTQN: x{grid.get('frames_scale', {}).get('dtqn', 1.0)} of "
             f"the frames), seeds {grid['seeds']}, symbolic view. Rule: the configuration with the largest mean area "
             "under the return curve (AUC: the frame-weighted mean return over the run, `return_auc`) over the tasks "
             "and seeds is the agent's choice. Cells: mean AUC over seeds (each seed's), and the mean final return "
             "(last 20,480 frames)."), "",
             "| agent | configuration | " + " | ".join(f"{t} AUC" for t in tasks) + " | mean AUC | "
             + " | ".join(f"{t} final" for t in tasks) + " | chosen |",
             "| --- | --- | " + " | ".join("---" for _ in tasks) + " | --- | " + " | ".join("---" for _ in tasks)
             + " | --- |"]
    chosen = {}
    for agent in agents:
        complete = {name: statistics.mean(v for t in tasks for v in table[(agent, name)][t])
                    for name in grid["grids"][agent]
                    if all(len(table[(agent, name)][t]) == len(grid["seeds"]) for t in tasks)}
        best = max(complete, key=complete.get) if len(complete) == len(grid["grids"][agent]) else None
        if best is not None:
            chosen[agent] = {"configuration": best, "settings": grid["grids"][agent][best] or {}}
        for name in grid["grids"][agent]:
            cells = []
            for t in tasks:
                v = table[(agent, name)][t]
                cells.append(f"{statistics.mean(v):.3f} ({', '.join(f'{x:.2f}' for x in v)})" if v else "—")
            fin = [f"{statistics.mean(finals[(agent, name)][t]):.3f}" if finals[(agent, name)][t] else "—"
                   for t in tasks]
            mean = f"{complete[name]:.3f}" if name in complete else "—"
            mark = "**chosen**" if name == best else ""
            lines.append(f"| {agent} | {name} | " + " | ".join(cells) + f" | {mean} | " + " | ".join(fin)
                         + f" | {mark} |")
    lines += ["", _cpu_time_line("CPU time of the finished runs", seconds)]
    if missing:
        lines += ["", f"Not finished yet ({len(missing)} runs): agents without a complete grid have no choice."]
    lines += ["", "![AUC per configuration](sweep.png)"]
    lines += ["", "Commands:", "", "```", ".venv/bin/python recipes/study.py sweep run --agents "
              + " ".join(agents) + f" --root {args.root} --jobs 2",
              f".venv/bin/python recipes/study.py sweep report --root {args.root} --out {args.out}", "```"]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    (out / "chosen.yaml").write_text(yaml.safe_dump(chosen, sort_keys=False))
    if args.apply:
        tuned_path = pathlib.Path(args.apply)
        tuned = (yaml.safe_load(tuned_path.read_text()) or {}) if tuned_path.is_file() else {}
        tuned.update(chosen)
        header = ("# The tuning sweep's choice per agent (written by recipes/study.py sweep report --apply;\n"
                  "# train.py applies an agent's entry with settings=tuned). Sweep: docs/results/sweep.\n"
                  "# An entry `same_as: <agent>` (the ablations') takes that agent's choice.\n")
        tuned_path.write_text(header + yaml.safe_dump(tuned, sort_keys=False))
        print(f"applied the choices of {', '.join(chosen) or 'no agent'} to {tuned_path}")
    with (out / "sweep.csv").open("w", newline="") as f:
        import csv

        writer = csv.DictWriter(f, fieldnames=["agent", "config", "task", "seed", "frames", "auc", "final_return"])
        writer.writeheader()
        writer.writerows(rows_csv)
    if rows_csv:
        from elsllm_rl.analysis.figures import plot_sweep

        plot_sweep(rows_csv, out / "sweep.png", title=f"Tuning sweep: {budget}, seeds {grid['seeds']}")
    print("\n".join(lines))
    return 0


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="run the grid")
    p_run.add_argument("--envs", nargs="+", required=True)
    p_run.add_argument("--agents", nargs="+", default=["elsllm", "ppo", "lstm_ppo", "helm"])
    p_run.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p_run.add_argument("--total-frames", type=int, required=True)
    p_run.add_argument("--root", required=True)
    p_run.add_argument("--jobs", type=int, default=1,
                       help="train.py processes at once, each with cores/jobs torch threads (default 1)")
    p_run.add_argument("--results", default=None,
                       help="a report folder (study.py report --out): runs whose files are committed there are done")
    p_run.add_argument("overrides", nargs="*", help="extra key=value overrides for train.py (after --)")
    p_rep = sub.add_parser("report", help="copy results and write the table and curves")
    p_rep.add_argument("--root", required=True)
    p_rep.add_argument("--out", required=True)
    p_rep.add_argument("--threshold", type=float, default=0.8, help="return for the frames-to-return column")
    p_rep.add_argument("--title", default=None, help="the figure's title, before its frames per run (default: "
                       "the --out folder's name)")
    p_rep.add_argument("--floor", type=pathlib.Path, default=None, metavar="JSON",
                       help="the uniform-random policy's episode returns per task ({task: {\"returns\": [...]}}, as "
                            "reproduce.py's random_policy.json): its mean is drawn as a dashed line on the task's "
                            "panels and stated under the table")
    p_sweep = sub.add_parser("sweep", help="the tuning sweep of recipes/configs/sweep.yaml")
    sweep_sub = p_sweep.add_subparsers(dest="sweep_command", required=True)
    p_srun = sweep_sub.add_parser("run", help="run the sweep's grid (resumable)")
    p_srun.add_argument("--agents", nargs="+", default=["ppo", "elsllm", "helm", "lstm_ppo", "dtqn"])
    p_srep = sweep_sub.add_parser("report", help="rank each agent's configurations and write the choice")
    p_srep.add_argument("--out", required=True)
    p_srep.add_argument("--apply", default=None, metavar="TUNED_YAML",
                        help="also write the choices into this file (recipes/configs/tuned.yaml: settings=tuned)")
    for sp in (p_srun, p_srep):
        sp.add_argument("--grid", type=pathlib.Path, default=ROOT / "recipes" / "configs" / "sweep.yaml")
        sp.add_argument("--root", required=True)
    p_srun.add_argument("--jobs", type=int, default=2)
    p_srun.add_argument("--results", default=str(ROOT / "docs" / "results" / "sweep"),
                        help="committed sweep results: runs already there are not run again")
    args = parser.parse_args(argv)
    if args.command == "sweep":
        return sweep_run(args) if args.sweep_command == "run" else sweep_report(args)
    return run(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
