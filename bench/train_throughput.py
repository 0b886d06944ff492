"""End-to-end training throughput (collection + PPO updates) of every agent on DoorKey-5x5.

16 envs, the recipe's DoorKey-5x5 settings (rollout 32, 3 epochs, 8 minibatches), the
embedded MiniLM for ELSLLM and HELM; single process (Collector) and 2 workers
(MultiSyncCollector), side by side in one run. fps is frames over the wall time of the
measured iterations (the first iterations, start-up and warm-up, are left out).

Usage: .venv/bin/python bench/train_throughput.py [--obs-modes symbolic rgb] [--iterations 6]
"""
from __future__ import annotations

import argparse
import csv
import tempfile

from _doc import write_section

from elsllm_rl.run import load_config
from elsllm_rl.training import train

AGENTS = ("ppo", "elsllm", "helm", "lstm_ppo", "elsllm_train_input", "elsllm_train_llm", "dtqn")
#: agents that train in one process only
SINGLE_PROCESS = ("elsllm_train_input", "elsllm_train_llm", "dtqn")


def measure(agent: str, obs_mode: str, workers: int, iterations: int, warmup: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        # DTQN updates once per env step (0.1-0.5 s each here): short rounds of 16 x 2 steps
        rollout = 2 if agent == "dtqn" else 32
        frames = 16 * rollout * (iterations + warmup)
        extra = ["dtqn_prefill=0"] if agent == "dtqn" else []  # measure with its updates running
        cfg = load_config(
            [
                f"agent={agent}", "env=DoorKey-5x5", f"env_options={{obs_mode: {obs_mode}}}", f"num_workers={workers}",
                f"total_frames={frames}", f"run_dir={tmp}/run", "progress=false", "checkpoint_every=1000",
                f"rollout_len={rollout}", *extra,
            ]
        )
        train(cfg)
        with open(f"{tmp}/run/metrics.csv") as f:
            rows = list(csv.DictReader(f))[warmup:]
        time = sum(float(r["time_collect"]) + float(r["time_update"]) for r in rows)
        return 16 * rollout * len(rows) / time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--obs-modes", nargs="+", default=["symbolic", "rgb"])
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    results = {}
    for mode in args.obs_modes:
        for workers in (1, 2):
            for agent in AGENTS:
                if workers > 1 and agent in SINGLE_PROCESS:
                    continue
                fps = measure(agent, mode, workers, args.iterations, args.warmup)
                results[(mode, workers, agent)] = fps
                print(f"{mode:>8} workers={workers} {agent:>8}: {fps:7.0f} frames/s", flush=True)
    lines = [
        "## Training throughput (`bench/train_throughput.py`)",
        "",
        "DoorKey-5x5, 16 envs, rollout 32, 3 epochs x 8 minibatches, embedded MiniLM (W=128) for "
        f"ELSLLM and HELM; frames/s of collection + updates over {args.iterations} iterations after "
        f"{args.warmup} warm-up iterations. DTQN: 16 envs x 2 steps between update rounds, one "
        "update per env step, measured with its updates running (no random prefill); the ablations and DTQN "
        "train in one process (n/a with 2 workers).",
        "",
        "| observation | workers | " + " | ".join(AGENTS) + " | ELSLLM / PPO |",
        "| --- | --- | " + " | ".join("---" for _ in AGENTS) + " | --- |",
    ]
    for mode in args.obs_modes:
        for workers in (1, 2):
            cells = [f"{results[(mode, workers, a)]:.0f}" if (mode, workers, a) in results else "n/a" for a in AGENTS]
            ratio = results[(mode, workers, "elsllm")] / results[(mode, workers, "ppo")]
            lines.append(f"| {mode} | {workers} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    section = "\n".join(lines)
    print()
    print(section)
    if not args.no_doc:
        write_section("train_throughput", section)


if __name__ == "__main__":
    main()
