"""Run a grid of training runs (agents x envs x seeds) and report them under docs/results/.

    .venv/bin/python recipes/study.py run --envs Unlock RedBlueDoors-6x6 \\
        --agents elsllm ppo lstm_ppo helm --seeds 0 1 2 --total-frames 300000 \\
        --root runs/minigrid_300k -- "env_options={obs_mode: symbolic}"
    .venv/bin/python recipes/study.py report --root runs/minigrid_300k --out docs/results/minigrid_300k

A finished run is skipped and a stopped one resumes, so a study can be stopped and
restarted at will; ``--jobs 2`` runs two at a time with one torch thread each (their output
goes to study.log in each run directory). ``report`` copies each run's metrics.csv,
summary.json and config.json, draws the curves and writes the table of the final-window
figures to README.md in the output folder, over every run committed there; ``run --results
OUT`` skips the runs committed there.

``sweep run`` runs the tuning grid of sweep.yaml (each agent's configurations x tasks x
seeds, the same budget for all; resumable like ``run``) and ``sweep report`` ranks each
agent's configurations and writes the table, the choices (chosen.yaml) and the CPU-hours:

    .venv/bin/python recipes/study.py sweep run --agents ppo elsllm --root runs/sweep --jobs 2
    .venv/bin/python recipes/study.py sweep report --root runs/sweep --out docs/results/sweep
"""
from __future__ import annotations

import argparse
import logging
import pathlib
import sys

from elsllm_rl.experiments.jobs import run_jobs
from elsllm_rl.experiments.study import grid_jobs, report_study
from elsllm_rl.experiments.sweep import report_sweep, sweep_jobs


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="run the grid")
    p_run.add_argument("--envs", nargs="+", required=True)
    p_run.add_argument("--agents", nargs="+", default=["elsllm", "ppo", "lstm_ppo", "helm"])
    p_run.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p_run.add_argument("--total-frames", type=int, required=True)
    p_run.add_argument("--root", required=True)
    p_run.add_argument("--jobs", type=int, default=1, help="runs at once, each with cores/jobs torch threads")
    p_run.add_argument("--results", default=None, help="a report folder: runs whose files are committed there are done")
    p_run.add_argument("overrides", nargs="*", help="extra key=value train overrides (after --)")
    p_rep = sub.add_parser("report", help="copy results and write the table and curves")
    p_rep.add_argument("--root", required=True)
    p_rep.add_argument("--out", required=True)
    p_rep.add_argument("--threshold", type=float, default=0.8, help="return for the frames-to-return column")
    p_rep.add_argument("--title", default=None, help="the figure's title, before its frames per run")
    p_rep.add_argument("--floor", type=pathlib.Path, default=None, metavar="JSON",
                       help="the uniform-random policy's episode returns per task ({task: {\"returns\": [...]}})")
    p_sweep = sub.add_parser("sweep", help="the tuning sweep of sweep.yaml")
    sweep_sub = p_sweep.add_subparsers(dest="sweep_command", required=True)
    p_srun = sweep_sub.add_parser("run", help="run the sweep's grid (resumable)")
    p_srun.add_argument("--agents", nargs="+", default=["ppo", "elsllm", "helm", "lstm_ppo", "dtqn"])
    p_srun.add_argument("--jobs", type=int, default=2)
    p_srun.add_argument("--results", default="docs/results/sweep", help="committed sweep results: not run again")
    p_srep = sweep_sub.add_parser("report", help="rank each agent's configurations and write the choice")
    p_srep.add_argument("--out", required=True)
    p_srep.add_argument("--apply", default=None, metavar="TUNED_YAML",
                        help="also write the choices into this file (elsllm_rl/run/configs/tuned.yaml)")
    for sp in (p_srun, p_srep):
        sp.add_argument("--grid", type=pathlib.Path, default=None, help="default: the shipped sweep.yaml")
        sp.add_argument("--root", required=True)
    return parser


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.command == "run":
            jobs = grid_jobs(args.envs, args.agents, args.seeds, args.total_frames, args.root, args.overrides,
                             args.jobs, args.results)
            return run_jobs(jobs, args.jobs)
        if args.command == "report":
            print(f"wrote {report_study(args.root, args.out, args.threshold, args.title, args.floor)}")
            return 0
        if args.sweep_command == "run":
            jobs = sweep_jobs(args.agents, args.root, args.results, args.grid, args.jobs)
            print(f"[sweep] {len(jobs)} runs to do", flush=True)
            return run_jobs(jobs, args.jobs, tag="sweep")
        chosen = report_sweep(args.root, args.out, args.grid, args.apply)
        picks = ", ".join(f"{agent} {choice['configuration']}" for agent, choice in chosen.items())
        print(f"chosen: {picks or 'none yet'}")
        return 0
    except (ValueError, FileNotFoundError) as err:
        print(f"study.py: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
