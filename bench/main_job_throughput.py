"""Training throughput at the main job's setting: ELSLLM (before and after issue 12, and its
reduced precisions) and HELM against memory-free PPO, measured side by side in one run.

The setting of issue 12: MiniGrid-DoorKey-5x5, symbolic view, 16 envs, rollout 128, 4 epochs
of 8 minibatches, one process, seed 0: the main job's configuration (Makefile MAIN_ARGS).

1. End to end: PPO, ELSLLM and HELM each train ``--frames`` frames from scratch (early
   training has long episodes and a cold retrieval cache, later training 10-step episodes
   and a reset in most steps); fps over the summed collection + update time.
2. Late training, where the belief's cost counts most: with the policies just trained,
   each variant collects ``--batches`` batches of 2,048 frames (after two warm-up batches),
   and the variants take turns, twice, the better round kept, so that the machine's
   drifts hit them alike. Late fps = 2,048 / (collection + the agent's PPO update time,
   the mean of its last 20 training iterations; the belief's variants share the update).

Usage: .venv/bin/python bench/main_job_throughput.py [--frames 102400] [--batches 5] [--no-doc]
"""
from __future__ import annotations

import argparse
import csv
import platform
import statistics
import tempfile
import time

import torch
from torchrl.collectors import Collector

from _doc import publish
from _general_pass import use_general_pass

from elsllm_rl import BeliefTransform
from elsllm_rl.evaluation.trained_agent import load_trained_agent
from elsllm_rl.run import load_config
from elsllm_rl.training import train

MAIN = [
    "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "lm=minilm", "rollout_len=128", "epochs=4",
    "minibatches=8", "lr=2.5e-4", "gae_lambda=0.95", "ent_coef=0.01", "seed=0", "progress=false",
    "checkpoint_every=1000",
]
BATCH = 16 * 128
#: (label, trained agent, belief overrides)
VARIANTS = [
    ("PPO (no memory)", "ppo", {}),
    ("ELSLLM before (reference kernel, no start cache)", "elsllm", {"general pass": True, "belief_start_cache": 0}),
    ("ELSLLM", "elsllm", {}),
    ("ELSLLM, lm_dtype=bfloat16", "elsllm", {"lm_dtype": "bfloat16"}),
    ("ELSLLM, lm_dtype=int8", "elsllm", {"lm_dtype": "int8"}),
    ("HELM", "helm", {}),
]


def train_agent(agent: str, frames: int, root: str) -> dict:
    run_dir = f"{root}/{agent}"
    summary = train(load_config([*MAIN, f"agent={agent}", f"total_frames={frames}", f"run_dir={run_dir}"]))
    with open(f"{run_dir}/metrics.csv") as f:
        rows = list(csv.DictReader(f))
    total = sum(float(r["time_collect"]) + float(r["time_update"]) for r in rows[1:])
    return {
        "run_dir": run_dir, "fps": BATCH * (len(rows) - 1) / total,
        "update": statistics.mean(float(r["time_update"]) for r in rows[-20:]), "return": summary["final_return"],
    }


def collect_seconds(run_dir: str, overrides: dict, batches: int) -> float:
    """Seconds per 2,048-frame batch of the trained policy's collection (after 2 warm-up batches)."""
    overrides = dict(overrides)
    general = overrides.pop("general pass", False)
    agent = load_trained_agent(run_dir, num_envs=16, seed=4242, overrides=overrides)
    if general:  # the belief step before issue 12
        for transform in agent.env.transform.modules():
            if isinstance(transform, BeliefTransform):
                use_general_pass(transform.lm.kernel)
    collector = Collector(agent.env, agent.policy, frames_per_batch=BATCH, total_frames=BATCH * (batches + 2),
                          auto_register_policy_transforms=False)
    times, t = [], time.perf_counter()
    for _ in collector:
        now = time.perf_counter()
        times.append(now - t)
        t = now
    collector.shutdown()
    return statistics.mean(times[2:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=102400)
    parser.add_argument("--batches", type=int, default=5)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        trained = {}
        for agent in ("ppo", "elsllm", "helm"):
            trained[agent] = train_agent(agent, args.frames, root)
            r = trained[agent]
            print(f"{agent}: {r['fps']:.0f} fps end to end, update {r['update']:.2f} s per batch late, "
                  f"final return {r['return']:.3f}", flush=True)
        collect: dict[str, float] = {}
        for _ in range(2):
            for label, agent, overrides in VARIANTS:
                s = collect_seconds(trained[agent]["run_dir"], overrides, args.batches)
                collect[label] = min(collect.get(label, float("inf")), s)
                print(f"  {label}: collect {s:.2f} s per batch", flush=True)
    late = {label: BATCH / (collect[label] + trained[agent]["update"]) for label, agent, _ in VARIANTS}
    ppo = late["PPO (no memory)"]
    lines = [
        "## Training throughput at the main job's setting (`bench/main_job_throughput.py`)",
        "",
        f"Machine: {platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}. "
        "DoorKey-5x5 symbolic, 16 envs, rollout 128, 4 epochs x 8 minibatches, one process, seed 0, all in one run. "
        f"End to end: {args.frames:,} frames from scratch (PPO, ELSLLM and HELM at their defaults). Late: the "
        f"trained policies collect {args.batches} batches of 2,048 frames per variant (two rounds, taking turns, "
        "the better kept), plus the agent's PPO update time late in its training; the belief variants share "
        "ELSLLM's policy and update.",
        "",
        "| agent | end-to-end fps | late collect s / batch | update s / batch | late fps | late fps / PPO's |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for label, agent, overrides in VARIANTS:
        e2e = f"{trained[agent]['fps']:.0f}" if not overrides else "—"
        lines.append(
            f"| {label} | {e2e} | {collect[label]:.2f} | {trained[agent]['update']:.2f} | {late[label]:.0f} | "
            f"{late[label] / ppo:.2f} |"
        )
    publish("main_job_throughput", "\n".join(lines), write=not args.no_doc)


if __name__ == "__main__":
    main()
