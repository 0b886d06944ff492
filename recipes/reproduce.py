"""Reproduce the seed's experiments and write docs/results/REPORT.md: one command.

    .venv/bin/python recipes/reproduce.py --budget cpu --dry-run          # the plan: runs, frames, hours; what is done and left
    .venv/bin/python recipes/reproduce.py --budget cpu --jobs 2           # run (resumable) and report
    .venv/bin/python recipes/reproduce.py --budget cpu --report-only      # REPORT.md from the runs there
    .venv/bin/python recipes/reproduce.py --budget smoke --root /tmp/r --out /tmp/r/results   # CI: ~minutes

Experiments (``--only``, names as in the seed):

- ``fig5``: RandomMaze; PPO, LSTM-PPO, ELSLLM.
- ``fig6``: the seven MiniGrid tasks (symbolic view); PPO, LSTM-PPO, DTQN, HELM, ELSLLM.
- ``table1``: DTQN's final returns on the fig6 runs.
- ``fig7``: Procgen maze, miner, caveflyer, dodgeball (memory mode); PPO, LSTM-PPO, HELM, ELSLLM;
  and the uniform-random policy's returns on each task (96 episodes, played once and kept
  in fig7/random_policy.json), the floor the report sets each agent against and the
  figure draws as a dashed line.
- ``fig8``: Unlock; ELSLLM, ELSLLM-TrainInput, ELSLLM-TrainLLM.
- ``table2``: the critic's value MSE on sampled Unlock episodes (``recipes/evaluate.py
  --value-error``) of the fig6 Unlock runs of PPO, LSTM-PPO, HELM and ELSLLM.
- ``fig6rgb`` (opt in, not a seed name): PPO, HELM and ELSLLM on the seed's own RGB partial
  view for DoorKey-5x5, Unlock and RedBlueDoors-6x6.

Budgets: ``paper`` is the seed's (MiniGrid 1,000 or 2,000 PPO epochs of 2,048 frames by task
as Figure 6 says, Procgen 25M frames, RandomMaze HELM's 2M, the ablations 2,000 epochs) and
runs on the GPU where there is one (``device=auto``); ``cpu`` what fits this 2-core machine
(the hours the dry run states); ``smoke`` a few hundred frames per run with the tiny LM (CI
runs it). Every agent runs at its tuned settings
(``settings=tuned``: recipes/configs/tuned.yaml, from the tuning sweep) where the sweep has
chosen them (Figure 8's two ablations take ELSLLM's choice: ``same_as: elsllm``), HELM's
per-task settings otherwise. The runs go through the study runner
(``recipes/study.py``), task by task in one pool (``--jobs 2`` runs two at a time): a run
finished in the run directories, or committed under the output folder by an earlier report,
is skipped, and a stopped one resumes. Each experiment's table and figure are written by
``study.py report``, then the verdicts into REPORT.md.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pathlib
import re
import statistics
import subprocess
import sys
from dataclasses import dataclass, field

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
sys.path.insert(0, str(ROOT))

import study  # recipes/study.py: the resumable grid runner and its report

MINIGRID = ["DoorKey-5x5", "DoorKey-6x6", "Dynamic-Obstacles-Random-6x6", "FourRooms", "KeyCorridorS3R1",
            "RedBlueDoors-6x6", "Unlock"]
LONG_TASKS = {"FourRooms", "RedBlueDoors-6x6", "Unlock"}  # 2,000 PPO epochs in Figure 6, the others 1,000
PROCGEN = ["procgen:maze", "procgen:miner", "procgen:caveflyer", "procgen:dodgeball"]
EPOCH = 16 * 128  # frames of one PPO iteration ("epoch") at the seed's 16 envs x 128 steps
BUDGETS = ("smoke", "cpu", "paper")
#: the tiny, fast configuration of the smoke budget
SMOKE = ["lm=tiny", "window=16", "num_envs=2", "rollout_len=16", "minibatches=2", "epochs=1", "features=16",
         "dtqn_prefill=32", "dtqn_context=8", "dtqn_buffer=2048", "dtqn_batch=4", "dtqn_target_update_frames=64",
         "dtqn_updates_per_step=0.0625"]


@dataclass
class Experiment:
    """A block of runs: ``envs x agents x seeds`` at ``frames(env, budget)``."""

    name: str
    title: str
    envs: dict[str, list[str]]  # budget -> envs
    agents: list[str]
    frames: dict[str, object]  # budget -> frames, or a function of the env
    overrides: list[str] = field(default_factory=list)

    scale: dict[str, dict[str, float]] = field(default_factory=dict)  # budget -> agent -> frame scale
    threshold: float = 0.8  # the return of the results table's "frames to return" column

    def frames_for(self, env: str, budget: str, agent: str | None = None) -> int:
        value = self.frames[budget]
        frames = int(value(env) if callable(value) else value)
        return int(frames * self.scale.get(budget, {}).get(agent, 1.0))


EXPERIMENTS = {
    "fig5": Experiment(
        "fig5", "Figure 5: RandomMaze", {"smoke": ["RandomMaze"], "cpu": ["RandomMaze"], "paper": ["RandomMaze"]},
        ["ppo", "lstm_ppo", "elsllm"], {"smoke": 256, "cpu": 300_000, "paper": 2_000_000},
    ),
    "fig6": Experiment(
        "fig6", "Figure 6 and Table 1: seven MiniGrid tasks, symbolic view",
        {"smoke": ["Unlock"], "cpu": MINIGRID, "paper": MINIGRID},
        ["ppo", "lstm_ppo", "dtqn", "helm", "elsllm"],
        {"smoke": 640, "cpu": lambda env: 600_000 if env in LONG_TASKS else 300_000,
         "paper": lambda env: (2000 if env in LONG_TASKS else 1000) * EPOCH},
        ["env_options={obs_mode: symbolic}"],
        # (smoke: 640 frames, so that an Unlock episode (288 steps at most) ends in each of the 2 envs)
        # DTQN's update (32 slices x 50 steps through its transformer) makes it ~8x slower a
        # frame than ELSLLM here: half the frames at the cpu budget, said in every table
        scale={"cpu": {"dtqn": 0.5}},
    ),
    # not in the seed's list: its own observation (the RGB partial view, 56x56) on three of
    # Figure 6's tasks, where the perceptual encoder is weaker (issue 14); opt in with --only
    "fig6rgb": Experiment(
        "fig6rgb", "Figure 6 on the RGB partial view (three tasks)",
        {"smoke": ["Unlock"], "cpu": ["DoorKey-5x5", "Unlock", "RedBlueDoors-6x6"],
         "paper": ["DoorKey-5x5", "Unlock", "RedBlueDoors-6x6"]},
        ["ppo", "helm", "elsllm"],
        {"smoke": 640, "cpu": lambda env: 600_000 if env in LONG_TASKS else 300_000,
         "paper": lambda env: (2000 if env in LONG_TASKS else 1000) * EPOCH},
        ["env_options={obs_mode: rgb}"],
    ),
    "fig7": Experiment(
        "fig7", "Figure 7: Procgen (memory mode)", {"smoke": ["procgen:maze"], "cpu": PROCGEN, "paper": PROCGEN},
        ["ppo", "lstm_ppo", "helm", "elsllm"], {"smoke": 256, "cpu": 50_000, "paper": 25_000_000},
        # MiniGrid's 0.8 would be a twelfth of a level here: each of the four games pays 10 for
        # completing one, so 5 is completing it about half the time
        threshold=5.0,
    ),
    "fig8": Experiment(
        "fig8", "Figure 8: the ablations on Unlock", {"smoke": ["Unlock"], "cpu": ["Unlock"], "paper": ["Unlock"]},
        ["elsllm", "elsllm_train_input", "elsllm_train_llm"], {"smoke": 640, "cpu": 400_000, "paper": 2000 * EPOCH},
        ["env_options={obs_mode: symbolic}"],
    ),
}
DERIVED = {"table1": "fig6", "table2": "fig6"}  # tables read the runs of a figure
SEED_CLAIMS = ("fig5", "fig6", "table1", "fig7", "fig8", "table2")  # REPORT.md has a verdict for each, run or not
#: the seed's Table 1: DTQN's final return, mean and std over its seeds
SEED_TABLE1 = {"DoorKey-5x5": (0.94, 0.0), "DoorKey-6x6": (0.31, 0.29), "Dynamic-Obstacles-Random-6x6": (0.94, 0.0),
               "FourRooms": (0.09, 0.02), "KeyCorridorS3R1": (0.0, 0.0), "RedBlueDoors-6x6": (0.0, 0.0),
               "Unlock": (0.64, 0.3)}
TABLE2_AGENTS = ["ppo", "lstm_ppo", "helm", "elsllm"]
SEED_TABLE2 = {"ppo": 0.0207, "lstm_ppo": 0.1686, "helm": 0.0098, "elsllm": 0.0004}


def seeds_for(budget: str) -> list[int]:
    return [0] if budget == "smoke" else [0, 1, 2]


#: Procgen frames/s where no Procgen run is committed yet: a PPO iteration (16 envs x 128
#: steps, IMPALA CNN, 3 epochs) took about a minute on this machine's 2 cores (issue 15)
PROCGEN_FALLBACK_FPS = EPOCH / 60


#: frames/s on MiniGrid's RGB view (56x56, a CNN encoder) over the symbolic view (7x7x3),
#: per agent: docs/benchmarks.md, "Training throughput", single process (bench/train_throughput.py).
#: The dry run's clock for RGB runs until one of that agent is committed
RGB_OVER_SYMBOLIC_FPS = {"ppo": 234 / 854, "elsllm": 145 / 327, "helm": 161 / 360, "lstm_ppo": 185 / 394,
                         "elsllm_train_input": 35 / 56, "elsllm_train_llm": 33 / 42, "dtqn": 1 / 6}


def family(env: str, obs_mode: str | None = None) -> str:
    """The family whose frames/s a run shares: ``procgen``, ``randommaze`` (its 9x9 RGB view
    goes through a three-layer CNN: a PPO update there took about 9x one on MiniGrid's
    symbolic view, and PPO ran about 3x slower), ``rgb`` (MiniGrid's RGB view,
    its default ``obs_mode``) or ``grid`` (MiniGrid's symbolic view)."""
    if env.startswith("procgen:"):
        return "procgen"
    if env == "RandomMaze":
        return "randommaze"
    return "rgb" if env in MINIGRID and (obs_mode or "rgb") == "rgb" else "grid"


def obs_mode_of(overrides: list[str]) -> str | None:
    """The ``obs_mode`` an experiment's overrides set (``env_options={obs_mode: rgb}``), if any."""
    found = [m.group(1) for o in overrides if (m := re.search(r"obs_mode:\s*(\w+)", o))]
    return found[-1] if found else None


def measured_fps() -> dict[tuple[str, str], float]:
    """Median training frames/s of each (agent, env family) over the runs committed under
    docs/results (this machine, one torch thread beside a second run): the dry run's clock.
    Where an agent has runs at the settings the grids give it (``tuned`` for a swept agent),
    only those count: PPO's rollout and epochs set its cost, the ablations' most of all."""
    tuned = tuned_agents()
    fps: dict[tuple[str, str], dict[bool, list[float]]] = {}
    for path in (ROOT / "docs" / "results").rglob("metrics.csv"):
        config = path.parent / "config.json"
        if not config.is_file():
            continue
        cfg = json.loads(config.read_text())
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if r.get("fps")]
        if len(rows) > 3:
            agent = cfg.get("agent")
            key = (agent, family(str(cfg.get("env")), (cfg.get("env_options") or {}).get("obs_mode")))
            as_grid = cfg.get("settings", "helm") == grid_settings(agent, tuned)
            fps.setdefault(key, {}).setdefault(as_grid, []).append(
                statistics.median(float(r["fps"]) for r in rows[2:]))
    return {k: statistics.median(v.get(True) or v[False]) for k, v in fps.items()}


def plan(budget: str, only: list[str]) -> list[tuple[str, str, str, int, int]]:
    """``(experiment, env, agent, seed, frames)`` of every run the experiments need."""
    runs = []
    for name in sorted({DERIVED.get(n, n) for n in only}):
        exp = EXPERIMENTS[name]
        for env in exp.envs[budget]:
            for agent in exp.agents:
                for seed in seeds_for(budget):
                    runs.append((name, env, agent, seed, exp.frames_for(env, budget, agent)))
    return runs


def print_plan(budget: str, only: list[str], jobs: int, root: pathlib.Path | None = None,
               out: pathlib.Path | None = None) -> float:
    """Prints the plan: runs, frames and estimated CPU-hours per (experiment, env, agent),
    with how many of its seeds are finished in ROOT or committed under OUT; returns the
    estimated hours of the runs still to do."""
    fps = measured_fps()
    default = min(fps.values()) if fps else 100.0

    def rate(agent: str, env: str, exp: str) -> float:
        fam = family(env, obs_mode_of(EXPERIMENTS[exp].overrides))
        if (agent, fam) in fps:
            return fps[(agent, fam)]
        if fam == "procgen":
            return PROCGEN_FALLBACK_FPS
        symbolic = fps.get((agent, "grid"), default)
        if fam == "randommaze":  # the other agents' RandomMaze/symbolic ratio, until one of its runs is committed
            ratios = [v / fps[(a, "grid")] for (a, f), v in fps.items() if f == fam and (a, "grid") in fps]
            return symbolic * statistics.median(ratios) if ratios else symbolic
        if fam == "rgb":  # the slowest agent's ratio for an agent the benchmark has not measured
            return symbolic * RGB_OVER_SYMBOLIC_FPS.get(agent, min(RGB_OVER_SYMBOLIC_FPS.values()))
        return symbolic

    def finished(exp: str, agent: str, env: str, seed: int, frames: int) -> bool:
        return any(base is not None and study._finished(study._run_dir(base / exp, agent, env, seed), frames)
                   for base in (root, out))

    total_s = left_s = 0.0
    print(f"reproduce --budget {budget}: {', '.join(only)}")
    print(f"{'experiment':<8} {'env':<30} {'agent':<20} {'seeds':>5} {'done':>4} {'frames/run':>12} {'CPU-h':>7}")
    grouped: dict[tuple, list] = {}
    for exp, env, agent, seed, frames in plan(budget, only):
        grouped.setdefault((exp, env, agent, frames), []).append(seed)
    runs_left = 0
    for (exp, env, agent, frames), seeds in grouped.items():
        done = sum(finished(exp, agent, env, seed, frames) for seed in seeds)
        hours = len(seeds) * frames / rate(agent, env, exp) / 3600
        total_s += hours * 3600
        left_s += (len(seeds) - done) * frames / rate(agent, env, exp)
        runs_left += len(seeds) - done
        print(f"{exp:<8} {env:<30} {agent:<20} {len(seeds):>5} {done:>4} {frames:>12,} {hours:>7.1f}")
    hours = total_s / 3600
    rates = ", ".join(f"{a} {v:.0f}" for (a, fam), v in sorted(fps.items()) if fam == "grid")
    print(f"total: {len(plan(budget, only))} runs, {hours:.1f} CPU-hours at the committed runs' frames/s on this "
          f"machine (symbolic grids: {rates}; RandomMaze: those times the other agents' median "
          f"RandomMaze/symbolic ratio where none of its runs is committed; MiniGrid's "
          f"RGB view: those times the benchmark's rgb/symbolic ratio where no RGB run is committed; Procgen: "
          f"{PROCGEN_FALLBACK_FPS:.0f} where no Procgen run is committed); about {hours / jobs:.1f} hours with "
          f"--jobs {jobs}")
    if runs_left:
        print(f"left: {runs_left} runs not finished, {left_s / 3600:.1f} CPU-hours (a run under way counts whole), "
              f"about {left_s / 3600 / jobs:.1f} hours with --jobs {jobs}")
    else:
        print("left: nothing; every run of the plan is finished (in runs/ or committed); "
              "--report-only rewrites the reports")
    return left_s / 3600


def tuned_agents() -> set[str]:
    """Agents the tuning sweep has chosen settings for (recipes/configs/tuned.yaml)."""
    import yaml

    path = ROOT / "recipes" / "configs" / "tuned.yaml"
    return set(yaml.safe_load(path.read_text()) or {}) if path.is_file() else set()


def grid_settings(agent: str, tuned: set[str]) -> str:
    """The ``settings=`` the grids give ``agent``: the sweep's where it has chosen them
    (``tuned``), HELM's per-task settings otherwise."""
    return "tuned" if agent in tuned else "helm"


def run_experiments(budget: str, only: list[str], root: pathlib.Path, out: pathlib.Path, jobs: int,
                    extra: list[str]) -> int:
    """Runs every experiment's grid through one pool of ``jobs`` train.py processes, in task
    order (a task's agents and seeds, DTQN's slower runs among them, start before the next
    task's, so the blocks finish one after another and can be committed as they do), and
    skips runs finished in ROOT or committed under OUT by an earlier report."""
    tuned = tuned_agents()
    todo = []
    for name in sorted({DERIVED.get(n, n) for n in only}):
        exp = EXPERIMENTS[name]
        for env in exp.envs[budget]:
            for seed in seeds_for(budget):
                for agent in exp.agents:
                    settings = grid_settings(agent, tuned)
                    # the paper's budgets are GPU work: its runs take the GPU where there is one
                    overrides = [*exp.overrides, f"settings={settings}", *(SMOKE if budget == "smoke" else []),
                                 *(["device=auto"] if budget == "paper" else []), *extra]
                    args = argparse.Namespace(envs=[env], agents=[agent], seeds=[seed],
                                              total_frames=exp.frames_for(env, budget, agent), root=str(root / name),
                                              results=str(out / name), jobs=jobs, overrides=overrides)
                    todo += study.grid_commands(args)
    code = study.run_commands(todo, jobs, tag="reproduce")
    if code:
        print(f"reproduce: a run failed (exit code {code}); its study.log says why", file=sys.stderr)
    return code


# ---------------------------------------------------------------------- the report
def _finals(results: pathlib.Path) -> dict[tuple[str, str], list[float]]:
    """Final returns per (env, agent); NaN where no episode ended in a run's final window."""
    out: dict[tuple[str, str], list[float]] = {}
    for path in sorted(results.glob("*/summary.json")):
        s = json.loads(path.read_text())
        value = s.get("final_return")
        out.setdefault((s["env"], s["agent"]), []).append(math.nan if value is None else float(value))
    return out


def _aucs(results: pathlib.Path) -> dict[tuple[str, str], list[float]]:
    """Each run's area under its return curve (``return_auc``: the frame-weighted mean
    return over the run) per (env, agent), from the ``metrics.csv`` beside each summary."""
    from elsllm_rl.analysis import return_auc
    from elsllm_rl.run import read_metrics

    out: dict[tuple[str, str], list[float]] = {}
    for path in sorted(results.glob("*/summary.json")):
        s = json.loads(path.read_text())
        if (path.parent / "metrics.csv").is_file():
            auc = return_auc(read_metrics(path.parent), int(s["frames"]))
            out.setdefault((s["env"], s["agent"]), []).append(auc)
    return out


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


def compare(a: list[float], b: list[float], seed: int = 0,
            margin: float = PRACTICAL_MARGIN) -> tuple[str, float, float, float]:
    """``a`` against ``b`` (final returns over seeds): ahead or behind when the 95% bootstrap
    interval of the difference of the means excludes 0 and the difference is at least
    ``margin``, level otherwise; and (difference, low, high)."""
    import numpy as np

    a, b = [x for x in a if not math.isnan(x)], [x for x in b if not math.isnan(x)]
    if not a or not b:
        return "no episode ended", math.nan, math.nan, math.nan
    if len(a) < MIN_SEEDS or len(b) < MIN_SEEDS:
        diff = (statistics.mean(a) - statistics.mean(b)) if a and b else math.nan
        return "too few seeds", diff, math.nan, math.nan
    rng = np.random.default_rng(seed)
    xa, xb = np.asarray(a), np.asarray(b)
    boots = [rng.choice(xa, len(xa)).mean() - rng.choice(xb, len(xb)).mean() for _ in range(2000)]
    low, high = np.percentile(boots, [2.5, 97.5])
    diff = float(xa.mean() - xb.mean())
    verdict = "ahead" if low > 0 and diff >= margin else "behind" if high < 0 and diff <= -margin else "level"
    return verdict, diff, float(low), float(high)


def _verdict_lines(title: str, claim: str, verdict: str, evidence: list[str]) -> list[str]:
    return [f"### {title}", "", f"**Seed's claim.** {claim}", "", f"**Verdict: {verdict}.**", "", *evidence, ""]


def _cell(verdict: str, diff: float, low: float, high: float) -> str:
    """A table cell of :func:`compare`'s result: ``level (+0.002 [-0.002, +0.006])``."""
    if math.isnan(diff):
        return verdict
    return f"{verdict} ({diff:+.3f}" + (f" [{low:+.3f}, {high:+.3f}])" if not math.isnan(low) else ")")


def _pairwise(finals, envs, agent, others) -> tuple[list[str], dict[str, dict[str, str]]]:
    rows = ["| task | " + " | ".join(f"{agent} vs {o}" for o in others) + " |",
            "| --- | " + " | ".join("---" for _ in others) + " |"]
    verdicts: dict[str, dict[str, str]] = {}
    for env in envs:
        cells = []
        for o in others:
            if (env, agent) not in finals or (env, o) not in finals:
                cells.append("not run")
                verdicts.setdefault(env, {})[o] = "not run"
                continue
            v, d, lo, hi = compare(finals[(env, agent)], finals[(env, o)])
            verdicts.setdefault(env, {})[o] = v
            cells.append(_cell(v, d, lo, hi))
        rows.append(f"| {env} | " + " | ".join(cells) + " |")
    return rows, verdicts


def _view_rows(rgb, symbolic, envs: list[str], agents: list[str]) -> list[str]:
    """One row per (task, agent) run on both views: the mean final return on each (seeds
    in brackets) and the RGB view against the symbolic one: *higher*, *lower* or *level* by
    :func:`compare`'s rule."""
    rows = ["| task | agent | symbolic (seeds) | RGB (seeds) | RGB against symbolic [95% CI] |",
            "| --- | --- | --- | --- | --- |"]

    def mean(values: list[float]) -> str:
        kept = [x for x in values if not math.isnan(x)]
        return f"{statistics.mean(kept):.3f} ({len(values)})" if kept else f"no episode ended ({len(values)})"

    for env in envs:
        for agent in agents:
            if (env, agent) not in rgb or (env, agent) not in symbolic:
                continue
            v, d, lo, hi = compare(rgb[(env, agent)], symbolic[(env, agent)])
            read = _cell({"ahead": "higher", "behind": "lower"}.get(v, v), d, lo, hi)
            rows.append(f"| {env} | {agent} | {mean(symbolic[(env, agent)])} | {mean(rgb[(env, agent)])} | {read} |")
    return rows


def _all_ahead(got: list[str]) -> str:
    """The verdict of a claim that ELSLLM is ahead in every one of these comparisons."""
    if not got or "not run" in got:
        return "inconclusive at this budget (not run)"
    if all(x == "ahead" for x in got):
        return "holds"
    return "does not hold" if "behind" in got else "inconclusive at this budget"


def _random_floor(results: pathlib.Path) -> dict[str, list[float]]:
    """The random policy's episode returns per task (``random_policy_returns``' JSON there)."""
    path = results / "random_policy.json"
    return {e: r["returns"] for e, r in json.loads(path.read_text()).items()} if path.is_file() else {}


def _means_rows(finals, envs: list[str], agents: list[str], floor: dict[str, list[float]] | None = None) -> list[str]:
    """One row per task: each agent's mean final return with its 95% bootstrap interval
    over seeds (``not run`` where it has no run there); with ``floor`` (episode returns of
    the random policy per task) a first column of its mean and interval over episodes, and
    each agent *above*, *below* or *level with* it by :func:`compare`'s rule."""
    from elsllm_rl.analysis.statistics import bootstrap_ci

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
                    v = compare(values, base)[0]
                    side = {"ahead": "above", "behind": "below", "level": "level with"}.get(v)
                    cell += f", {side} random" if side else ""
                cells.append(cell)
        rows.append(f"| {env} | " + " | ".join(cells) + " |")
    return rows


def _ahead_claim(finals, envs: list[str], others: list[str], title: str, claim: str,
                 decisive: list[str] | None = None, note: str | None = None) -> list[str]:
    """A claim that ELSLLM is ahead of ``others``: the pairwise table over ``envs`` and the
    verdict over the ``decisive`` tasks (all of ``envs`` by default), ``note`` below the table."""
    rows, v = _pairwise(finals, envs, "elsllm", others)
    got = [x for e in (envs if decisive is None else decisive) for x in v.get(e, {}).values()]
    return _verdict_lines(title, claim, _all_ahead(got), rows + (["", note] if note else []))


def _against_seed(mean: float, low: float, high: float, seed: float, lower_is_better: bool = False) -> str:
    """Where this project's number stands against the seed's: its 95% interval above, below
    or around the seed's mean (the seed's own spread is not used: it gives no intervals)."""
    if math.isnan(mean):
        return "no episode ended"
    side = "above" if low > seed else "below" if high < seed else "level"
    if side != "level":
        better = (side == "below") == lower_is_better
        side += " (better)" if better else " (worse)"
    return side


def _table1(finals, envs) -> tuple[str, str, str, list[str]]:
    """Table 1's claim, DTQN's numbers here beside the seed's, and the verdict."""
    from elsllm_rl.analysis.statistics import bootstrap_ci

    rows = ["| task | DTQN here: mean [95% CI] | seeds | the seed's mean ± std | here against the seed |",
            "| --- | --- | --- | --- | --- |"]
    means = {}
    for env in envs:
        seed_mean, seed_std = SEED_TABLE1[env]
        values = [x for x in finals.get((env, "dtqn"), []) if not math.isnan(x)]
        if (env, "dtqn") not in finals:
            rows.append(f"| {env} | not run | 0 | {seed_mean:.2f} ± {seed_std:.2f} | - |")
            continue
        mean, low, high = bootstrap_ci(values)                      # NaNs when no value
        enough = len(values) >= MIN_SEEDS
        if enough:
            means[env] = mean
        against = _against_seed(mean, low, high, seed_mean) if enough or not values else "too few seeds"
        rows.append(f"| {env} | {mean:.3f} [{low:.3f}, {high:.3f}] | {len(finals[(env, 'dtqn')])} | "
                    f"{seed_mean:.2f} ± {seed_std:.2f} | {against} |")
    long_run = [e for e in envs if e in LONG_TASKS and e in means]
    long_all = [e for e in envs if e in LONG_TASKS]
    verdict = ("inconclusive at this budget (not run)" if not long_run else
               "does not hold" if any(means[e] >= 0.9 for e in long_run) else
               "holds" if len(long_run) == len(long_all) else
               f"inconclusive at this budget ({len(long_run)} of {len(long_all)} of those tasks run)")
    return ("Table 1: DTQN on the seven MiniGrid tasks",
            ("DTQN (its paper's hyperparameters) does not fully converge on FourRooms, RedBlueDoors-6x6 and Unlock "
             "within the budget (here: a final return below 0.9). The seed's Table 1: DK5 0.94 ± 0, DK6 0.31 ± 0.29, "
             "DOR 0.94 ± 0, FR 0.09 ± 0.02, KC 0 ± 0, RBD 0 ± 0, Unlock 0.64 ± 0.3."),
            verdict, rows)


def write_report(budget: str, out: pathlib.Path, only: list[str], path: pathlib.Path | None = None) -> pathlib.Path:
    """REPORT.md (at ``path``, default ``out/REPORT.md``): a verdict per claim of the seed,
    from the runs reported under ``out``.

    Every claim of the seed gets its verdict whichever experiments ``only`` names (a claim
    whose runs are not there yet reads *inconclusive at this budget (not run)*); the opt-in
    RGB section is written when named or when its results are under ``out``."""
    path = path or out / "REPORT.md"
    # every claim of the seed, whichever experiments ran this time: the ones not run yet say so
    claims = [*SEED_CLAIMS, *only] + (["fig6rgb"] if (out / "fig6rgb").is_dir() else [])
    prefix = "" if path.parent == out else f"{out.relative_to(path.parent)}/"
    lines = [f"# Reproducing the seed: verdicts at the `{budget}` budget", "",
             (f"Written by `recipes/reproduce.py --budget {budget}` from the runs reported beside it. A verdict is "
              "*holds*, *does not hold* or *inconclusive at this budget*; pairwise comparisons are of the final "
              "return (mean over the episodes of each run's last 20,480 frames), with the 95% bootstrap interval "
              "of the difference of the means over seeds: *ahead*/*behind* when it excludes 0 and the difference is "
              f"at least {PRACTICAL_MARGIN} (about 3 steps of a MiniGrid episode), *level* when not."), ""]
    lines += ["| experiment | frames per run here | the seed's | seeds | results |", "| --- | --- | --- | --- | --- |"]

    def fmt(d: dict[str, int]) -> str:
        return ", ".join(sorted({f"{v:,}" for v in d.values()}))

    for name, exp in EXPERIMENTS.items():
        paper = {e: exp.frames_for(e, "paper") for e in exp.envs["paper"]}
        here = {e: exp.frames_for(e, budget) for e in exp.envs[budget]}
        scaled = "; ".join(f"{a}: x{k:g}" for a, k in exp.scale.get(budget, {}).items())
        lines.append(f"| {exp.title} | {fmt(here)}{f' ({scaled})' if scaled else ''} | {fmt(paper)} | "
                     f"{len(seeds_for(budget))} | [{prefix}{name}/]({prefix}{name}/README.md) |")
    lines.append("")

    def section(name, read=_finals):
        return read(out / name) if (out / name).is_dir() else {}

    if "fig6" in claims or "table1" in claims:
        finals = section("fig6")
        envs = EXPERIMENTS["fig6"].envs[budget]
        base = ["ppo", "lstm_ppo", "dtqn", "helm"]
        rows, v = _pairwise(finals, envs, "elsllm", base)
        ran = [e for e in envs if all(v[e][o] in DECIDED for o in base)]
        behind = [e for e in ran if any(v[e][o] == "behind" for o in base)]
        on_par = [e for e in ran if all(v[e][o] in ("ahead", "level") for o in base)]
        partial = f" ({len(ran)} of {len(envs)} tasks run)" if len(ran) < len(envs) else ""
        some = any(v[e][o] != "not run" for e in envs for o in base)
        verdict = ("inconclusive at this budget (" + ("no task has enough seeds of every agent yet" if some else "not run")
                   + ")" if not ran else "does not hold" if behind
                   else "holds" if len(on_par) == len(envs) else "inconclusive at this budget" + partial)
        lines += _verdict_lines(
            "Figure 6: ELSLLM best or on par with the strongest baseline on every MiniGrid task",
            "ELSLLM consistently achieves either the best results or on par with the strongest baseline.",
            verdict, [*rows, "", f"Behind some baseline on: {', '.join(behind) or 'none'}."])
        with_helm = [e for e in envs if v[e]["helm"] != "not run"]
        helm_v = [v[e]["helm"] for e in with_helm if v[e]["helm"] in DECIDED]
        lines += _verdict_lines(
            "Figure 6: HELM significantly inferior to ELSLLM", "HELM ... remains significantly inferior to ELSLLM.",
            "inconclusive at this budget (not run)" if not helm_v else
            # behind anywhere, or level on most of the seven tasks, decides it before every task has run
            "does not hold" if any(x == "behind" for x in helm_v) or helm_v.count("level") > len(envs) / 2 else
            "holds" if len(helm_v) == len(envs) and all(x == "ahead" for x in helm_v) else
            "inconclusive at this budget" + (f" ({len(helm_v)} of {len(envs)} tasks run)"
                                             if len(helm_v) < len(envs) else ""),
            ["ELSLLM vs HELM per task: " + ", ".join(e + " " + v[e]["helm"] for e in with_helm) + "."
             if with_helm else "ELSLLM vs HELM per task: not run."])
        rows_l, vl = _pairwise(finals, envs, "lstm_ppo", ["ppo"])
        got = [vl[e]["ppo"] for e in envs if vl[e]["ppo"] in DECIDED]
        lines += _verdict_lines(
            "Figure 6: LSTM-PPO mixed against memory-free PPO",
            "LSTM-PPO exhibits mixed performance compared to memory-free PPO: outperforming on certain tasks while "
            "underperforming on others.",
            "inconclusive at this budget" if not got else
            "holds" if "ahead" in got and "behind" in got else "does not hold" if len(got) == len(envs) and
            len(set(got)) == 1 and got[0] != "level" else "inconclusive at this budget", rows_l)
        lines += _verdict_lines(*_table1(finals, envs))
    if "fig5" in claims:
        lines += _ahead_claim(
            section("fig5"), ["RandomMaze"], ["ppo", "lstm_ppo"],
            "Figure 5: ELSLLM ahead of PPO and LSTM-PPO on RandomMaze",
            "ELSLLM shows consistent advantages across RandomMaze, Minigrid and Procgen Maze tasks.")
    if "fig7" in claims:
        envs = EXPERIMENTS["fig7"].envs[budget]
        lines += _ahead_claim(
            section("fig7"), envs, ["ppo", "lstm_ppo", "helm"],
            "Figure 7: ELSLLM ahead on Dodgeball and Miner; every method fails on Caveflyer",
            "On the Dodgeball and Miner tasks, ELSLLM exhibits clear advantages ... All four methods fail ... in "
            "the Caveflyer task.",
            decisive=[e for e in envs if e in ("procgen:dodgeball", "procgen:miner")],
            note="Every agent runs at its MiniGrid sweep choice (`settings=tuned`); none was tuned on Procgen.")
        # the Caveflyer half of the claim has no threshold in the seed: the returns are shown, not judged
        lines += [("Each agent's final return (mean [95% CI] over seeds, seeds in brackets), beside the uniform-random "
                   "policy's (over its episodes, on levels apart from the training seeds'): an agent *above random* "
                   "has learned something by this budget. The verdict is on Dodgeball and Miner. The Caveflyer half "
                   "of the claim (every method fails) is not judged: the seed sets no return below which a method "
                   "fails, and far short of the seed's budget a return level with random does not tell failing "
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
                 "`same_as: elsllm` in recipes/configs/tuned.yaml), so they differ only in the memory path.")
        # the seed's Figure 8 is curves: how early each variant learns, beside the verdict's final return
        rows, _ = _pairwise(section("fig8", _aucs), ["Unlock"], "elsllm", ["elsllm_train_input", "elsllm_train_llm"])
        lines += [("The area under the return curve (the frame-weighted mean return over each run, which rewards "
                   "learning early; not part of the verdict above), by the same rule:"), "", *rows, ""]
    if "fig6rgb" in claims:
        rgb_envs, rgb_agents = EXPERIMENTS["fig6rgb"].envs[budget], EXPERIMENTS["fig6rgb"].agents
        baselines = [a for a in rgb_agents if a != "elsllm"]
        finals, symbolic = section("fig6rgb"), section("fig6")
        rows, _ = _pairwise(finals, rgb_envs, "elsllm", baselines)
        rows_symbolic, _ = _pairwise(symbolic, rgb_envs, "elsllm", baselines)
        lines += ["### The RGB partial view (not a claim of the seed: its own observation, issue 14)", "",
                  "ELSLLM against PPO and HELM on the 56x56 RGB view, where the CNN's encoding is weaker:", "",
                  *rows, "", "The same comparisons on the symbolic view (Figure 6's runs):", "", *rows_symbolic, "",
                  ("Each agent's final return on the two views (mean over seeds), and the RGB view against the "
                   "symbolic one (higher or lower when the interval of the difference excludes 0 and it is at "
                   f"least {PRACTICAL_MARGIN}):"), "", *_view_rows(finals, symbolic, rgb_envs, rgb_agents), ""]
    if "table2" in claims:
        table_path = out / "table2" / "value_error.json"
        table = json.loads(table_path.read_text()) if table_path.is_file() else {}
        rows = ["| agent | value MSE here [95% CI] | seeds (MSE each) | states | the seed's MSE | here against the seed |",
                "| --- | --- | --- | --- | --- | --- |"]
        for a in TABLE2_AGENTS:
            r = table.get(a)
            each = ", ".join(f"s{s} {m:.4f}" for s, m in (r or {}).get("per_seed", {}).items())
            rows.append(f"| {a} | " + (f"{r['mse']:.4f} [{r['low']:.4f}, {r['high']:.4f}] | {each} | {r['states']}"
                                       if r else "not run | - | -") + f" | {SEED_TABLE2[a]} | "
                        + (_against_seed(r["mse"], r["low"], r["high"], SEED_TABLE2[a], lower_is_better=True)
                           if r else "-") + " |")
        order_here = sorted(table, key=lambda a: table[a]["mse"])
        order_seed = sorted(SEED_TABLE2, key=SEED_TABLE2.get)
        lines += _verdict_lines(
            "Table 2: ELSLLM's value estimates the most accurate on Unlock",
            "ELSLLM's estimated V-values are the most accurate (MSE: ELSLLM 0.0004 < HELM 0.0098 < PPO 0.0207 < "
            "LSTM-PPO 0.1686).",
            "inconclusive at this budget (not run)" if len(table) < len(TABLE2_AGENTS) else
            "holds" if order_here[0] == "elsllm" else "does not hold",
            [*rows, "", (f"Order here (lowest first): {', '.join(order_here) or 'n/a'}; the seed's: "
                         f"{', '.join(order_seed)}.")])
    # whole or not at all: two reproduce commands (fig7 and fig8 in two shells) may write it at once
    partial = path.with_name(f".{path.name}.{os.getpid()}")
    partial.write_text("\n".join(lines) + "\n")
    os.replace(partial, path)
    print(f"wrote {path}")
    return path


def value_error_table(budget: str, root: pathlib.Path, out: pathlib.Path, episodes: int) -> None:
    """Table 2: every finished Unlock run of fig6 (each agent's seeds, trained the full
    budget) through ``evaluate.py --value-error``, one JSON per run under OUT/table2, then
    each agent's seeds pooled into one MSE with a bootstrap interval stratified by seed.

    A run already evaluated there (same frames) is not evaluated again, and a committed
    evaluation whose checkpoint this machine lacks (run directories stay out of git) still
    counts: the table is rebuilt from OUT/table2, so a report on another machine loses nothing."""
    from elsllm_rl.evaluation.value_error import pool_value_errors

    frames = EXPERIMENTS["fig6"].frames_for("Unlock", budget)
    target_dir = out / "table2"
    target_dir.mkdir(parents=True, exist_ok=True)
    table = {}
    for agent in TABLE2_AGENTS:
        for run_dir in sorted((root / "fig6").glob(f"{agent}_Unlock_s*")):
            target = target_dir / f"{run_dir.name}.json"
            if not (run_dir / "checkpoint.pt").is_file() or not study._finished(run_dir, frames):
                continue
            run_frames = json.loads((run_dir / "summary.json").read_text()).get("frames")
            done = json.loads(target.read_text()) if target.is_file() else {}
            if done.get("frames") == run_frames and "episode_mse" in done.get("value_error", {}):
                continue  # evaluated already, with the per-episode errors the pooling needs
            cmd = [sys.executable, str(ROOT / "recipes" / "evaluate.py"), str(run_dir), "--episodes", str(episodes),
                   "--sample", "--value-error", "--json", str(target)]
            print("[reproduce] " + " ".join(cmd), flush=True)
            if subprocess.call(cmd, cwd=ROOT) != 0:
                print(f"reproduce: Table 2's evaluation of {run_dir} failed; it is left out", file=sys.stderr)
        evaluated = {}
        for path in sorted(target_dir.glob(f"{agent}_Unlock_s*.json")):
            figures = json.loads(path.read_text())
            if "episode_mse" in figures.get("value_error", {}):
                evaluated[int(figures["seed"])] = figures
        if evaluated:
            seeds = sorted(evaluated)
            pooled = pool_value_errors([evaluated[s]["value_error"] for s in seeds])
            table[agent] = {**pooled, "seeds": seeds, "frames": min(evaluated[s]["frames"] for s in seeds),
                            "per_seed": {str(s): evaluated[s]["value_error"]["mse"] for s in seeds}}
    (target_dir / "value_error.json").write_text(json.dumps(table, indent=2) + "\n")


#: episodes of the uniform-random policy per Procgen task (16 envs, 6 each at the cpu budget)
RANDOM_EPISODES = {"smoke": 2, "cpu": 96, "paper": 96}
RANDOM_SEED = 1_000_000  # evaluate.py's: levels apart from every training seed's


def random_policy_returns(envs: list[str], path: pathlib.Path, episodes: int) -> dict[str, list[float]]:
    """The episode returns of the uniform-random policy on each of ``envs``: the floor that
    tells a run that learned something from one that has not, far short of the seed's
    budget. Kept in the JSON at ``path``; a task already there at this episode count is not
    played again, so a report on another machine reads the committed numbers."""
    import torch
    from torchrl.envs.utils import RandomPolicy

    from elsllm_rl.envs import make_env
    from elsllm_rl.evaluation.rollouts import envs_for_episodes, run_episodes

    table = json.loads(path.read_text()) if path.is_file() else {}
    for env_id in envs:
        if table.get(env_id, {}).get("episodes") == episodes:
            continue
        num_envs = envs_for_episodes(episodes, 16)
        print(f"[reproduce] the random policy on {env_id}: {episodes} episodes", flush=True)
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


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", choices=BUDGETS, required=True)
    parser.add_argument("--only", default=",".join(SEED_CLAIMS),
                        help="comma-separated: fig5, fig6, fig7, fig8, table1, table2 (and fig6rgb, opt in)")
    parser.add_argument("--root", default=None, help="run directories (default runs/reproduce_BUDGET)")
    parser.add_argument("--out", default=None, help="results and REPORT.md (default docs/results, smoke: ROOT/results)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=None, help="Table 2's sampled episodes (default 100; smoke 4)")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and the estimated hours, run nothing")
    parser.add_argument("--report-only", action="store_true", help="write the reports from the runs there")
    parser.add_argument("overrides", nargs="*", help="extra train.py overrides for every run (after --)")
    args = parser.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in only if s not in EXPERIMENTS and s not in DERIVED]
    if unknown:
        parser.error(f"unknown experiment(s) {', '.join(unknown)}; accepted: fig5, fig6, fig6rgb, fig7, fig8, table1, "
                     "table2")
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    root = pathlib.Path(args.root or ROOT / "runs" / f"reproduce_{args.budget}")
    out = pathlib.Path(args.out or (root / "results" if args.budget == "smoke" else ROOT / "docs" / "results"
                                    / f"reproduce_{args.budget}"))
    print_plan(args.budget, only, args.jobs, root, out)
    if args.dry_run:
        return 0
    if not args.report_only and (code := run_experiments(args.budget, only, root, out, args.jobs, args.overrides)):
        return code
    floor = out / "fig7" / "random_policy.json"
    if "fig7" in only:  # before fig7's figure, which draws it
        random_policy_returns(EXPERIMENTS["fig7"].envs[args.budget], floor, RANDOM_EPISODES[args.budget])
    for name in sorted({DERIVED.get(n, n) for n in only}):
        if any((root / name).glob("*/summary.json")) or any((out / name).glob("*/summary.json")):
            # the figure's title says the budget (Figure 7's cpu budget is 1/500 of the seed's frames)
            study.main(["report", "--root", str(root / name), "--out", str(out / name),
                        "--title", f"{EXPERIMENTS[name].title}, {args.budget} budget",
                        "--threshold", f"{EXPERIMENTS[name].threshold:g}",
                        *(["--floor", str(floor)] if name == "fig7" else [])])
    if "table2" in only:
        value_error_table(args.budget, root, out, args.episodes or (4 if args.budget == "smoke" else 100))
    # the cpu and paper budgets' verdicts are the project's: docs/results/REPORT.md
    report = None if args.budget == "smoke" or args.out else ROOT / "docs" / "results" / "REPORT.md"
    write_report(args.budget, out, only, report)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
