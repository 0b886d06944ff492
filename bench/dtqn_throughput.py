"""DTQN's training throughput as a function of its update ratio and network, side by side in one run.

DTQN's reference code does one gradient update (32 slices x 50 steps, online and target
forward, one backward) per environment step. On this machine one update costs a few tenths
of a second, so its frames/s is set by ``dtqn_updates_per_step``. Each setting collects
``32 / dtqn_updates_per_step`` frames per round (16 envs) and then makes 32 updates, with
no random prefill and no greedy evaluation, on DoorKey-5x5; fps is frames over the wall
time of the measured rounds (warm-up rounds left out). The column "update s" is the mean
time of one update. "GFLOP" is one update's floating-point work as
``torch.utils.flop_counter.FlopCounterMode`` counts it (the online pass with gradients,
the target pass, Double-Q's extra online pass, the observation embedding: everything the
loss and its backward run), "GFLOP/s" that work over "update s", beside this machine's
1024^3 float32 matmul rate measured in the same run: the update's floor is GFLOP over the
matmul rate (issue 45).

Usage: .venv/bin/python bench/dtqn_throughput.py [--ratios 1 0.25 0.0625] [--networks reference prenorm]
"""
from __future__ import annotations

import argparse
import csv
import math
import tempfile
import time
from types import SimpleNamespace

import torch

from _doc import write_section

from elsllm_rl.run import load_config
from elsllm_rl.training import train

NUM_ENVS = 16
UPDATES_PER_ROUND = 32


def matmul_gflops(n: int = 1024, repeats: int = 10) -> float:
    """This machine's float32 ``n x n`` matmul rate, GFLOP/s (best of ``repeats``)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def update_gflop(network: str, obs_mode: str) -> float:
    """One DTQN update's floating-point work, GFLOP: the online pass over 32 slices of 50
    steps with its backward, the target network's pass and Double-Q's extra online pass
    over the next observations (both without gradients), embedding included."""
    from torch.utils.flop_counter import FlopCounterMode

    from elsllm_rl.agents import get_agent, make_agent_env

    cfg = load_config(["agent=dtqn", "env=DoorKey-5x5", f"env_options={{obs_mode: {obs_mode}}}",
                       f"num_envs={NUM_ENVS}", f"dtqn_network={network}"])
    env = make_agent_env(cfg, 1, 0)
    net = get_agent("dtqn").build(env, SimpleNamespace(**cfg)).net
    b, t = cfg["dtqn_batch"], cfg["dtqn_context"]
    spec = env.observation_spec["observation"]
    obs = spec.rand((b, t)).reshape(b, t, *spec.shape[-3:])
    mask = torch.ones(b, t, dtype=torch.bool)
    with FlopCounterMode(display=False) as online:
        net(obs, mask).sum().backward()
    with FlopCounterMode(display=False) as forward, torch.no_grad():
        net(obs, mask)
    return (online.get_total_flops() + 2 * forward.get_total_flops()) / 1e9


def measure(ratio: float, obs_mode: str, iterations: int, warmup: int,
            network: str = "reference") -> tuple[float, float]:
    """(frames/s, seconds per update) of DTQN at ``dtqn_updates_per_step=ratio``."""
    rollout = max(1, round(UPDATES_PER_ROUND / ratio / NUM_ENVS))
    frames = NUM_ENVS * rollout  # per round
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config([
            "agent=dtqn", "env=DoorKey-5x5", f"env_options={{obs_mode: {obs_mode}}}", f"num_envs={NUM_ENVS}",
            f"rollout_len={rollout}", f"total_frames={frames * (iterations + warmup)}",
            "dtqn_prefill=0", f"dtqn_updates_per_step={ratio}", f"run_dir={tmp}/run", "progress=false",
            "checkpoint_every=1000", "dtqn_eval_every=0", f"dtqn_network={network}",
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
    parser.add_argument("--networks", nargs="+", default=["reference", "prenorm"])
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    if any(r <= 0 for r in args.ratios):
        raise SystemExit(f"--ratios must be positive, got {args.ratios}")
    peak = matmul_gflops()
    lines = [
        "## DTQN throughput vs update ratio (`bench/dtqn_throughput.py`)",
        "",
        (f"DoorKey-5x5, {NUM_ENVS} envs, DTQN's defaults (context 50, 2 layers, d_model 128, 32 slices a batch); "
         f"each round collects {UPDATES_PER_ROUND} / ratio frames then makes {UPDATES_PER_ROUND} updates; "
         f"{args.iterations} measured rounds after {args.warmup} warm-up, {torch.get_num_threads()} torch "
         f"threads. This machine's 1024^3 float32 matmul: {peak:.0f} GFLOP/s. x floor: update s over "
         "GFLOP / that rate."),
        "",
        "| network | observation | dtqn_updates_per_step | frames/s | update s | GFLOP | GFLOP/s | x floor |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for network in args.networks:
        for mode in args.obs_modes:
            gflop = update_gflop(network, mode)
            for ratio in args.ratios:
                fps, per_update = measure(ratio, mode, args.iterations, args.warmup, network)
                rate, floor = gflop / per_update, per_update / (gflop / peak)
                print(f"{network:>9} {mode:>8} updates/step={ratio:<7g} {fps:7.1f} frames/s  {per_update:.3f} "
                      f"s/update  {gflop:.2f} GFLOP  {rate:.0f} GFLOP/s  {floor:.1f}x floor", flush=True)
                lines.append(f"| {network} | {mode} | {ratio:g} | {fps:.1f} | {per_update:.3f} | {gflop:.2f} | "
                             f"{rate:.0f} | {floor:.1f} |")
    print("\n".join(lines))
    if not args.no_doc:
        write_section("dtqn_throughput", "\n".join(lines))


if __name__ == "__main__":
    main()
