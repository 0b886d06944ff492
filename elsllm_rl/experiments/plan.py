"""The plan of the paper's experiments at a budget: every run, and the dry run's clock."""
from __future__ import annotations

import csv
import json
import pathlib
import re
import statistics

from elsllm_rl.experiments.jobs import Job, settled
from elsllm_rl.experiments.specs import EPOCH, EXPERIMENTS, MINIGRID, SMOKE, experiments_run, seeds_for
from elsllm_rl.run import RunDir, read_yaml
from elsllm_rl.run.config import normalise_legacy

__all__ = [
    "PROCGEN_FALLBACK_FPS",
    "RESULTS",
    "RGB_OVER_SYMBOLIC_FPS",
    "RunClock",
    "family",
    "grid_settings",
    "measured_fps",
    "obs_mode_of",
    "plan",
    "plan_table",
    "run_clock",
    "run_overrides",
    "tuned_agents",
]

#: where the committed results are (relative to the repository root, where the recipes run)
RESULTS = pathlib.Path("docs") / "results"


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


def measured_fps(results: str | pathlib.Path = RESULTS) -> dict[tuple[str, str], float]:
    """Median training frames/s of each (agent, env family) over the runs committed under
    ``results``: the dry run's clock, for a run at one torch thread beside a second run
    (``--jobs 2`` on this machine's 2 cores, what the plan's hours divide by). Where an agent
    has runs at the settings the grids give it (``tuned`` for a swept agent), only those count:
    PPO's rollout and epochs set its cost, the ablations' most of all. Among those, only the
    runs recorded at one torch thread count where there are any
    (:meth:`~elsllm_rl.run.RunDir.torch_threads`): a run alone at two threads makes about 1.4x
    the frames/s of one of two runs side by side."""
    tuned = tuned_agents()
    fps: dict[tuple[str, str], dict[tuple[bool, bool], list[float]]] = {}
    for path in pathlib.Path(results).rglob("metrics.csv"):
        config = path.parent / "config.json"
        if not config.is_file():
            continue
        cfg = normalise_legacy(json.loads(config.read_text()))
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if r.get("fps")]
        if len(rows) > 3:
            agent = cfg.get("agent")
            key = (agent, family(str(cfg.get("env")), (cfg.get("env_options") or {}).get("obs_mode")))
            as_grid = cfg.get("settings", "per_task") == grid_settings(agent, tuned)
            one_thread = RunDir(path.parent).torch_threads() == 1
            fps.setdefault(key, {}).setdefault((as_grid, one_thread), []).append(
                statistics.median(float(r["fps"]) for r in rows[2:]))
    # the best-matching group: at the grid's settings first, then at one thread
    return {k: statistics.median(v[max(v)]) for k, v in fps.items()}


class RunClock:
    """The dry run's clock: the frames/s a run of ``agent`` on ``env`` (at ``obs_mode``) is
    expected to make on this machine, from the runs committed under ``results``
    (:func:`measured_fps`). Where none of that agent and family is committed: the agent whose
    settings it takes (``same_as``: the ablations, the controls), Procgen's fallback, the other
    agents' RandomMaze/symbolic ratio, or the benchmark's RGB/symbolic ratio; the slowest
    measured rate (100 frames/s with nothing committed) otherwise.

    Examples:
        >>> clock = RunClock({("ppo", "grid"): 1000.0})
        >>> clock("ppo", "DoorKey-5x5", "symbolic"), round(clock("ppo", "DoorKey-5x5", "rgb"))
        (1000.0, 274)
        >>> clock.seconds("ppo", "DoorKey-5x5", "symbolic", 300_000)
        300.0
    """

    def __init__(self, measured: dict[tuple[str, str], float]):
        self.measured = measured
        self.default = min(measured.values()) if measured else 100.0
        self.same_as = {a: e["same_as"] for a, e in read_yaml("tuned.yaml").items()
                        if isinstance(e, dict) and "same_as" in e}

    def __call__(self, agent: str, env: str, obs_mode: str | None = None) -> float:
        fps, fam = self.measured, family(env, obs_mode)
        if (agent, fam) in fps:
            return fps[(agent, fam)]
        if (self.same_as.get(agent), fam) in fps:
            return fps[(self.same_as[agent], fam)]
        if fam == "procgen":
            return PROCGEN_FALLBACK_FPS
        symbolic = fps.get((agent, "grid"), self.default)
        if fam == "randommaze":  # the other agents' RandomMaze/symbolic ratio, until one of its runs is committed
            ratios = [v / fps[(a, "grid")] for (a, f), v in fps.items() if f == fam and (a, "grid") in fps]
            return symbolic * statistics.median(ratios) if ratios else symbolic
        if fam == "rgb":  # the slowest agent's ratio for an agent the benchmark has not measured
            return symbolic * RGB_OVER_SYMBOLIC_FPS.get(agent, min(RGB_OVER_SYMBOLIC_FPS.values()))
        return symbolic

    def seconds(self, agent: str, env: str, obs_mode: str | None, frames: int, done: int = 0) -> float:
        """The expected seconds of a run of ``frames`` frames that has ``done`` of them
        (a run under way resumes from its checkpoint: :meth:`~elsllm_rl.run.RunDir.frames_done`)."""
        return max(frames - done, 0) / self(agent, env, obs_mode)


def run_clock(results: str | pathlib.Path = RESULTS) -> RunClock:
    """The dry run's clock of the runs committed under ``results``."""
    return RunClock(measured_fps(results))


def run_overrides(budget: str, name: str, agent: str, tuned: set[str], extra: list[str] = ()) -> list[str]:
    """The train overrides an experiment gives each of ``agent``'s runs at ``budget``: the
    experiment's own, the settings the grids give the agent (the sweep's where it has chosen
    them), the smoke budget's tiny configuration, the GPU for the paper's budget, then
    ``extra`` (the user's word wins)."""
    return [*EXPERIMENTS[name].overrides, f"settings={grid_settings(agent, tuned)}",
            *(SMOKE if budget == "smoke" else []), *(["device=auto"] if budget == "paper" else []), *extra]


def plan(budget: str, only: list[str]) -> list[tuple[str, str, str, int, int]]:
    """``(experiment, env, agent, seed, frames)`` of every run the experiments need."""
    runs = []
    for name in experiments_run(only):
        exp = EXPERIMENTS[name]
        for env in exp.envs[budget]:
            for agent in exp.agents:
                for seed in seeds_for(budget, name, env, agent):
                    runs.append((name, env, agent, seed, exp.frames_for(env, budget, agent)))
    return runs


def plan_table(budget: str, only: list[str], jobs: int, root: pathlib.Path | None = None,
               out: pathlib.Path | None = None, results: str | pathlib.Path = RESULTS) -> tuple[list[str], float]:
    """The dry run: runs, frames and estimated CPU-hours per (experiment, env, agent), with
    how many of its seeds are finished in ``root`` or committed under ``out``, clocked by
    the runs committed under ``results``.

    Returns:
        The table's lines, and the estimated hours of the runs still to do.
    """
    clock = run_clock(results)
    lines: list[str] = []
    tuned = tuned_agents()

    def finished(exp: str, agent: str, env: str, seed: int, frames: int) -> bool:
        """Finished with the configuration the plan makes today (a stale run is left to do)."""
        job = Job.of_grid(root or pathlib.Path("."), agent, env, seed, frames, run_overrides(budget, exp, agent, tuned))
        runs = (RunDir.named(base / exp, agent, env, seed) for base in (root, out) if base is not None)
        return settled(frames, job.overrides, *runs)[0]

    total_s = left_s = 0.0
    lines.append(f"reproduce --budget {budget}: {', '.join(only)}")
    lines.append(
        f"{'experiment':<14} {'env':<30} {'agent':<20} {'seeds':>5} {'done':>4} {'frames/run':>12} {'CPU-h':>7}"
    )
    grouped: dict[tuple, list] = {}
    for exp, env, agent, seed, frames in plan(budget, only):
        grouped.setdefault((exp, env, agent, frames), []).append(seed)
    runs_left = 0
    for (exp, env, agent, frames), seeds in grouped.items():
        unfinished = [seed for seed in seeds if not finished(exp, agent, env, seed, frames)]
        done = len(seeds) - len(unfinished)
        obs_mode = obs_mode_of(EXPERIMENTS[exp].overrides)
        run_s = clock.seconds(agent, env, obs_mode, frames)
        hours = len(seeds) * run_s / 3600
        total_s += len(seeds) * run_s
        # a run under way in ROOT counts the frames it has left (it resumes from its checkpoint)
        left_s += sum(clock.seconds(agent, env, obs_mode, frames,
                                    RunDir.named(root / exp, agent, env, seed).frames_done() if root else 0)
                      for seed in unfinished)
        runs_left += len(unfinished)
        lines.append(f"{exp:<14} {env:<30} {agent:<20} {len(seeds):>5} {done:>4} {frames:>12,} {hours:>7.1f}")
    hours = total_s / 3600
    rates = ", ".join(f"{a} {v:.0f}" for (a, fam), v in sorted(clock.measured.items()) if fam == "grid")
    lines.append(
        f"total: {len(plan(budget, only))} runs, {hours:.1f} CPU-hours at the committed runs' frames/s (on the "
        f"machines they ran on: a slower machine takes longer; symbolic grids: {rates}; RandomMaze: "
        f"those times the other agents' median RandomMaze/symbolic ratio where none of its runs is committed; "
        f"MiniGrid's RGB view: those times the benchmark's rgb/symbolic ratio where no RGB run is committed; Procgen: "
        f"{PROCGEN_FALLBACK_FPS:.0f} where no Procgen run is committed); about {hours / jobs:.1f} hours with "
        f"--jobs {jobs}"
    )
    if runs_left:
        lines.append(
            f"left: {runs_left} runs not finished, {left_s / 3600:.1f} CPU-hours (a run under way counts the frames "
            "it has left), "
            f"about {left_s / 3600 / jobs:.1f} hours with --jobs {jobs}"
        )
    else:
        lines.append(
            "left: nothing; every run of the plan is finished (in runs/ or committed); "
            "--report-only rewrites the reports"
        )
    return lines, left_s / 3600


def tuned_agents() -> set[str]:
    """Agents the tuning sweep has chosen settings for (``tuned.yaml``)."""
    return set(read_yaml("tuned.yaml"))


def grid_settings(agent: str, tuned: set[str]) -> str:
    """The ``settings=`` the grids give ``agent``: the sweep's where it has chosen them
    (``tuned``), HELM's per-task settings otherwise (``per_task``)."""
    return "tuned" if agent in tuned else "per_task"
