"""Collection frames/s with the Ray collector against the local collectors, side by side.

The main job's setting (ELSLLM with the embedded MiniLM, MiniGrid-DoorKey-5x5, symbolic view,
16 envs, rollout 128, so 2,048 frames a batch), an untrained policy: each collector yields
``--batches`` batches after one warm-up batch, and after each the learner's weights are
synced to the workers as in training (no PPO update: this measures the collector). The
collectors take turns, twice, the better round kept, so that the machine's drifts hit
them alike:

- local, 1 worker: ``Collector`` in the learner's process;
- local, 2 workers: ``MultiSyncCollector`` (subprocesses, shared-memory weights);
- Ray, 1 and 2 workers: ``RayCollector`` on a local Ray instance (actors, Gloo weights).

Also measures what crosses the network a Ray iteration: the batch each worker sends back
(observations, tokens, beliefs, ...) and the weights the learner sends each worker.
Writes its table into docs/benchmarks.md and the payload into docs/scale-out.md.

Usage: .venv/bin/python bench/ray_collector.py [--batches 4] [--no-doc]
"""
from __future__ import annotations

import argparse
import platform
import time
from types import SimpleNamespace

import torch
from _doc import DOC, publish, write_section
from tensordict import TensorDict

from elsllm_rl.agents import get_agent
from elsllm_rl.run import load_config
from elsllm_rl.training.collectors import make_collector
from elsllm_rl.agents.environment import make_agent_env

MAIN = ["agent=elsllm", "env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "lm=minilm", "num_envs=16",
        "rollout_len=128", "seed=0", "threads=1"]
VARIANTS = [("local, 1 worker (Collector)", "local", 1), ("local, 2 workers (MultiSyncCollector)", "local", 2),
            ("Ray, 1 worker", "ray", 1), ("Ray, 2 workers", "ray", 2)]


def nbytes(td: TensorDict) -> int:
    return sum(t.numel() * t.element_size() for t in td.values(True, True))


def measure(kind: str, workers: int, batches: int) -> tuple[float, TensorDict]:
    """Frames/s over ``batches`` batches after one warm-up batch; and the last batch."""
    torch.set_num_threads(1)  # the learner's process (and the in-process collector): one thread, as the workers
    cfg = load_config([*MAIN, f"collector={kind}", f"num_workers={workers}"])
    env = make_agent_env(cfg, cfg["num_envs"] // workers, 0)
    net = get_agent("elsllm").build(env, SimpleNamespace(**cfg))
    in_process = kind == "local" and workers == 1
    if not in_process:
        env.close()
    frames = cfg["num_envs"] * cfg["rollout_len"]
    collector = make_collector(cfg, env if in_process else None, net.policy, net.actor, (batches + 1) * frames, 0,
                               torch.device("cpu"))
    try:
        t0, data = 0.0, None
        for i, _data in enumerate(collector):
            if not in_process:
                collector.update_policy_weights_()
            if i == 0:
                t0 = time.perf_counter()
        rate = batches * frames / (time.perf_counter() - t0)
    finally:
        collector.shutdown()
    return rate, data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    best: dict[str, float] = {}
    last = None
    for round_ in range(2):
        for label, kind, workers in VARIANTS:
            rate, data = measure(kind, workers, args.batches)
            best[label] = max(best.get(label, 0.0), rate)
            if kind == "ray" and workers == 2:
                last = data
            print(f"round {round_ + 1}: {label}: {rate:,.0f} frames/s", flush=True)
    base = best[VARIANTS[0][0]]
    lines = [
        "## Ray collector against the local collectors (`bench/ray_collector.py`)",
        "",
        f"{platform.machine()}, one torch thread in every process (learner and workers); ELSLLM with the embedded "
        "MiniLM on DoorKey-5x5 (symbolic), 16 envs in all, rollout 128 (2,048 frames a batch), an untrained "
        f"policy, the weights synced after every batch, no PPO update; {args.batches} batches after a warm-up "
        "batch, the better of two rounds taken in turns, all in one run on a local Ray instance.",
        "",
        "| collector | frames/s | vs local, 1 worker |",
        "| --- | --- | --- |",
    ]
    lines += [f"| {label} | {best[label]:,.0f} | {best[label] / base:.2f}x |" for label, _, _ in VARIANTS]
    publish("ray_collector", "\n".join(lines), write=not args.no_doc)

    cfg = load_config([*MAIN, "collector=ray", "num_workers=2"])
    net = get_agent("elsllm").build(make_agent_env(cfg, 8, 0), SimpleNamespace(**cfg))
    per_worker = last[0]
    keys = sorted(
        per_worker.keys(True, True), key=lambda k: -per_worker.get(k).numel() * per_worker.get(k).element_size()
    )
    top = ", ".join(
        f"`{k if isinstance(k, str) else '/'.join(k)}` "
        f"{per_worker.get(k).numel() * per_worker.get(k).element_size() / 2**10:,.0f} KiB"
        for k in keys[:6]
    )
    weights = nbytes(TensorDict.from_module(net.actor))
    payload = (
        f"Measured by `bench/ray_collector.py` (ELSLLM, MiniLM, DoorKey-5x5 symbolic, 8 envs x 128 steps a worker): "
        f"each worker sends back **{nbytes(per_worker) / 2**20:.2f} MiB** a batch ({per_worker.numel():,} frames, "
        f"{nbytes(per_worker) / per_worker.numel():,.0f} bytes a frame); the largest entries: {top}. The learner "
        f"sends each worker the actor's weights, **{weights / 2**20:.2f} MiB**, after every update (the frozen LM "
        "never crosses the network: each worker loads its own)."
    )
    print("\n" + payload)
    if not args.no_doc:
        write_section("ray_payload", payload, doc=DOC.parent / "scale-out.md")


if __name__ == "__main__":
    main()
