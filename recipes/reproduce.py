"""Reproduce the paper's experiments and write docs/results/REPORT.md: one command.

    .venv/bin/python recipes/reproduce.py --budget cpu --dry-run          # the plan: runs, hours; done and left
    .venv/bin/python recipes/reproduce.py --budget cpu --jobs 2           # run (resumable) and report
    .venv/bin/python recipes/reproduce.py --budget cpu --jobs 2 --hours 3 # only the runs that end within 3 hours
    .venv/bin/python recipes/reproduce.py --budget cpu --report-only      # REPORT.md from the runs there
    .venv/bin/python recipes/reproduce.py --budget cpu --only fig5 --agents elsllm --seeds 4   # one cell's seed
    .venv/bin/python recipes/reproduce.py --budget smoke --root /tmp/r --out /tmp/r/results   # CI: ~minutes

Experiments (``--only``; elsllm_rl/experiments/specs.py defines them): fig5 (RandomMaze),
fig6 and table1 (seven MiniGrid tasks, symbolic view), fig7 (Procgen, memory mode, with the
uniform-random policy's floor), fig8 (the ablations on Unlock), table2 (the critic's value
MSE on the fig6 Unlock runs); opt in: fig6rgb (the RGB partial view on three tasks),
pretraining and pretrainingrgb (what pre-training buys: ELSLLM's cells against a random-weight
LM and a zero belief, on the symbolic and the RGB view).

Budgets: ``paper`` (the paper's; on the GPU where there is one), ``cpu`` (what fits this
2-core machine: the dry run states the hours) and ``smoke`` (a few hundred frames per run
with the tiny LM; CI runs it). Every agent runs at its tuned settings where the sweep has
chosen them. A run finished in the run directories, or committed under the output folder by
an earlier report, is skipped, and a stopped one resumes. Each experiment's table and
figure are written, then a verdict per claim of the paper into REPORT.md.
"""

from __future__ import annotations

import argparse
import logging
import sys

from elsllm_rl.experiments.plan import plan_table
from elsllm_rl.experiments.reproduce import experiment_jobs, folders, jobs_within, reproduce, resolve_only
from elsllm_rl.experiments.selection import Selection
from elsllm_rl.experiments.specs import BUDGETS, PAPER_CLAIMS
from elsllm_rl.run import check_overrides


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", choices=BUDGETS, required=True)
    parser.add_argument(
        "--only",
        default=",".join(PAPER_CLAIMS),
        help="comma-separated: fig5, fig6, fig7, fig8, table1, table2 (opt in: fig6rgb, pretraining, pretrainingrgb)",
    )
    parser.add_argument("--root", default=None, help="run directories (default runs/reproduce_BUDGET)")
    parser.add_argument(
        "--out", default=None, help="results and REPORT.md (default docs/results/reproduce_BUDGET, smoke: ROOT/results)"
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--episodes", type=int, default=None, help="Table 2's sampled episodes a run (default 100; smoke 2)"
    )
    parser.add_argument("--dry-run", action="store_true", help="print the plan and the estimated hours, run nothing")
    parser.add_argument("--report-only", action="store_true", help="write the reports from the runs there")
    parser.add_argument(
        "--hours", type=float, default=None,
        help="start only the runs that --jobs lanes end within this many hours by the dry run's clock "
        "(a machine held a fixed time: a run cut off there is lost); with --dry-run, say which",
    )
    parser.add_argument("--agents", default=None, help="start only these agents' runs (comma-separated)")
    parser.add_argument("--tasks", default=None, help="start only the runs on these tasks (comma-separated: "
                        "RandomMaze,DoorKey-6x6)")
    parser.add_argument("--seeds", default=None, help="start only these seeds' runs (comma-separated, ranges: 0,3-6)")
    parser.add_argument("overrides", nargs="*", help="extra train overrides for every run (after --)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[reproduce] %(message)s")
    try:
        only = resolve_only(args.only)
        check_overrides(args.overrides)
        selection = Selection.parse(args.agents, args.tasks, args.seeds)
        selection.check(args.budget, only)
    except ValueError as err:
        hint = " (--only takes one comma-separated list: --only fig6rgb,pretraining)" if any(
            "=" not in o for o in args.overrides) else ""
        parser.error(f"{err}{hint}")
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    if args.hours is not None and not args.hours > 0:
        parser.error(f"--hours must be above 0, got {args.hours:g}")
    root, out, _ = folders(args.budget, args.root, args.out)
    lines, _ = plan_table(args.budget, only, args.jobs, root, out)
    print("\n".join(lines), flush=True)
    if args.dry_run:
        if selection or args.hours is not None:
            jobs = experiment_jobs(args.budget, only, root, out, args.jobs, args.overrides, selection)
        if selection and args.hours is None:
            print(f"the selection ({selection}) starts {len(jobs)} run(s):", flush=True)
            print("\n".join(f"  {job.describe()}" for job in jobs), flush=True)
        if args.hours is not None:
            _, fits = jobs_within(jobs, args.jobs, args.hours)
            print("\n".join(fits), flush=True)
        return 0
    return reproduce(args.budget, only, args.root, args.out, args.jobs, args.overrides, args.report_only,
                     args.episodes, hours=args.hours, selection=selection)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
