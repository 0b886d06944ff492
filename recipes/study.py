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
figures (mean ± std over seeds) to README.md in the output folder.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
from collections import defaultdict

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _run_dir(root: pathlib.Path, agent: str, env: str, seed: int) -> pathlib.Path:
    return root / f"{agent}_{env.replace('/', '-').replace(':', '-')}_s{seed}"


def _commands(args) -> list[tuple[pathlib.Path, list[str]]]:
    """The train.py command of every run still to do, in grid order (env, seed, agent)."""
    root = pathlib.Path(args.root)
    todo = []
    threads = [f"threads={max(1, (os.cpu_count() or 1) // args.jobs)}"] if args.jobs > 1 else []
    for env in args.envs:
        for seed in args.seeds:
            for agent in args.agents:
                run_dir = _run_dir(root, agent, env, seed)
                summary = run_dir / "summary.json"
                if summary.is_file() and json.loads(summary.read_text()).get("frames", 0) >= args.total_frames:
                    print(f"[study] done already: {run_dir}", flush=True)
                    continue
                where = f"resume={run_dir}" if (run_dir / "checkpoint.pt").is_file() else f"run_dir={run_dir}"
                cmd = [
                    sys.executable, str(ROOT / "recipes" / "train.py"), f"agent={agent}", f"env={env}", f"seed={seed}",
                    f"total_frames={args.total_frames}", where, "progress=false", *threads, *args.overrides,
                ]
                todo.append((run_dir, cmd))
    return todo


def run(args) -> int:
    """Run the grid, ``args.jobs`` train.py processes at a time (each with cores/jobs threads)."""
    if args.jobs < 1:
        raise SystemExit(f"--jobs must be at least 1, got {args.jobs}")
    todo = _commands(args)

    def one(item) -> int:
        run_dir, cmd = item
        print("[study] " + " ".join(cmd), flush=True)
        run_dir.mkdir(parents=True, exist_ok=True)
        with open(run_dir / "study.log", "a") as log:
            # one job prints to the terminal; several would interleave, so each logs to its run
            out = {"stdout": log, "stderr": subprocess.STDOUT} if args.jobs > 1 else {}
            code = subprocess.call(cmd, cwd=ROOT, **out)
        print(f"[study] {'finished' if code == 0 else f'FAILED (exit code {code})'}: {run_dir}", flush=True)
        return code

    if args.jobs == 1:
        for item in todo:
            if code := one(item):
                return code
        return 0
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        codes = list(pool.map(one, todo))
    return max(codes, default=0)


def report(args) -> int:
    sys.path.insert(0, str(ROOT))
    from elsllm_rl.evaluation import frames_to_return, plot_runs, read_metrics

    root, out = pathlib.Path(args.root), pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    by_env: dict[str, list[pathlib.Path]] = defaultdict(list)
    finals: dict[tuple[str, str], list[dict]] = defaultdict(list)
    env_config: dict[str, dict] = {}  # the first run's config of each env (task defaults differ per env)
    for summary_path in sorted(root.glob("*/summary.json")):
        run_dir = summary_path.parent
        summary = json.loads(summary_path.read_text())
        dest = out / run_dir.name
        dest.mkdir(exist_ok=True)
        for name in ("metrics.csv", "summary.json", "config.json"):
            if (run_dir / name).is_file():
                shutil.copy(run_dir / name, dest / name)
        by_env[summary["env"]].append(dest)
        summary["frames_to_threshold"] = frames_to_return(read_metrics(run_dir), args.threshold, summary["final_window"])
        finals[(summary["env"], summary["agent"])].append(summary)
        if summary["env"] not in env_config and (run_dir / "config.json").is_file():
            env_config[summary["env"]] = json.loads((run_dir / "config.json").read_text())
    lines = [f"# {out.name}", "", "Final figures: mean over the episodes that ended in the last 20,480 environment "
             "frames of each run; mean ± std over seeds.", ""]
    lines += [(f"Frames to return {args.threshold}: the first frame count at which the mean return over the "
               "trailing 20,480-frame window reaches it, mean over the seeds that got there (how many did)."), ""]
    lines += [("| env | agent | seeds | frames | final return | final episode length | final success rate | "
               f"frames to return {args.threshold} |"),
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]

    def fmt(values):
        values = [v for v in values if v == v]
        if not values:
            return "n/a"
        if len(values) == 1:
            return f"{values[0]:.3f}"
        return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"

    def reached(runs):
        hits = [r["frames_to_threshold"] for r in runs if r["frames_to_threshold"] is not None]
        mean = f"{statistics.mean(hits) / 1000:.0f}k" if hits else "never"
        return f"{mean} ({len(hits)}/{len(runs)})"

    for (env, agent), runs in sorted(finals.items()):
        lines.append(
            f"| {env} | {agent} | {len(runs)} | {min(r['frames'] for r in runs)} | "
            f"{fmt([r['final_return'] for r in runs])} | {fmt([r['final_episode_length'] for r in runs])} | "
            f"{fmt([r['final_success_rate'] for r in runs])} | {reached(runs)} |"
        )
    lines.append("")
    for env, dirs in sorted(by_env.items()):
        png = out / f"curves_{env.replace('/', '-').replace(':', '-')}.png"
        plot_runs(dirs, png, title=env)
        lines.append(f"![{env}]({png.name})")
    keys = ("env_options", "num_envs", "rollout_len", "lr", "ent_coef", "ent_coef_final", "lm", "beta", "window")
    for env, config in sorted(env_config.items()):
        lines += ["", f"Configuration on {env} (keys every agent shares): "
                  + ", ".join(f"`{k}={config.get(k)}`" for k in keys)]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'README.md'}")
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
    p_run.add_argument("overrides", nargs="*", help="extra key=value overrides for train.py (after --)")
    p_rep = sub.add_parser("report", help="copy results and write the table and curves")
    p_rep.add_argument("--root", required=True)
    p_rep.add_argument("--out", required=True)
    p_rep.add_argument("--threshold", type=float, default=0.8, help="return for the frames-to-return column")
    args = parser.parse_args(argv)
    return run(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
