"""DTQN's training throughput as a function of its update ratio, side by side in one run.

DTQN's paper does one gradient update (32 slices x 50 steps, online and target forward,
one backward) per environment step. On this machine one update costs a few tenths of a
second, so its frames/s is set by ``dtqn_updates_per_step``. Each setting collects
``32 / dtqn_updates_per_step`` frames per round (16 envs) and then makes 32 updates, with
no random prefill, on DoorKey-5x5; fps is frames over the wall time of the measured
rounds (warm-up rounds left out). The column "update s" is the mean time of one update.

Usage: .venv/bin/python bench/dtqn_throughput.py [--ratios 1 0.25 0.0625] [--iterations 4]
"""
from __future__ import annotations

import argparse
import csv
import tempfile

from _doc import write_section

from elsllm_rl.run import load_config
from elsllm_rl.training import train

NUM_ENVS = 16
UPDATES_PER_ROUND = 32


def measure(ratio: float, obs_mode: str, iterations: int, warmup: int) -> tuple[float, float]:
    """(frames/s, seconds per update) of DTQN at ``dtqn_updates_per_step=ratio``."""
    rollout = max(1, round(UPDATES_PER_ROUND / ratio / NUM_ENVS))
    frames = NUM_ENVS * rollout  # per round
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config([
            "agent=dtqn", "env=DoorKey-5x5", f"env_options={{obs_mode: {obs_mode}}}", f"num_envs={NUM_ENVS}",
            f"rollout_len={rollout}", f"total_frames={frames * (iterations + warmup)}",
            "dtqn_prefill=0", f"dtqn_updates_per_step={ratio}", f"run_dir={tmp}/run", "progress=false",
            "checkpoint_every=1000",
        ])
        train(cfg)
        with open(f"{tmp}/run/metrics.csv") as f:
            rows = list(csv.DictReader(f))[warmup:]
    collect = sum(float(r["time_collect"]) for r in rows)
    update = sum(float(r["time_update"]) for r in rows)
    updates = len(rows) * int(frames * ratio)
    return frames * len(rows) / (collect + update), update / max(updates, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ratios", nargs="+", type=float, default=[1.0, 0.25, 0.0625])
    parser.add_argument("--obs-modes", nargs="+", default=["symbolic"])
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    if any(r <= 0 for r in args.ratios):
        raise SystemExit(f"--ratios must be positive, got {args.ratios}")
    lines = [
        "## DTQN throughput vs update ratio (`bench/dtqn_throughput.py`)",
        "",
        (f"DoorKey-5x5, {NUM_ENVS} envs, DTQN's defaults (context 50, 2 layers, d_model 128, 32 slices a batch); "
         f"each round collects {UPDATES_PER_ROUND} / ratio frames then makes {UPDATES_PER_ROUND} updates; "
         f"{args.iterations} measured rounds after {args.warmup} warm-up."),
        "",
        "| observation | dtqn_updates_per_step | frames/s | update s |",
        "| --- | --- | --- | --- |",
    ]
    for mode in args.obs_modes:
        for ratio in args.ratios:
            fps, per_update = measure(ratio, mode, args.iterations, args.warmup)
            print(f"{mode:>8} updates/step={ratio:<7g} {fps:7.1f} frames/s  {per_update:.3f} s/update", flush=True)
            lines.append(f"| {mode} | {ratio:g} | {fps:.1f} | {per_update:.3f} |")
    print("\n".join(lines))
    if not args.no_doc:
        write_section("dtqn_throughput", "\n".join(lines))


if __name__ == "__main__":
    main()
