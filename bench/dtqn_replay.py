"""What sampling DTQN's replay slices costs, by buffer fill: TorchRL's SliceSampler beside
``SliceReplay`` (issue 45: an update near its floor).

At DTQN's protocol (one update per env step) every sample follows a write. TorchRL's
``SliceSampler`` (fragmented mode, the loop's sampler before ``SliceReplay``) then rebuilds
its table of trajectory runs from the whole storage; ``SliceReplay`` updates its index as
steps are written and draws from the same distribution (``tests/training/test_slice_replay.py``).
Each fill is of 7x7x3 symbolic steps in 100-step episodes (the fields the DTQN loop stores),
32 slices of 50 steps a sample; "write + sample" is one 1-step write then one sample (one
env, one update), "sample" is a sample with no write before it; milliseconds, mean of
``--repeats``, in one process.

Usage: .venv/bin/python bench/dtqn_replay.py [--steps 10000 100000 300000] [--repeats 20] [--no-write]
"""
from __future__ import annotations

import argparse
import time

import torch
from _doc import publish
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from elsllm_rl.training.slice_replay import SliceReplay


def steps(n: int, first: int = 0) -> TensorDict:
    """``n`` steps of 100-step episodes, numbered from step ``first`` of the first episode."""
    k = torch.arange(first, first + n)
    return TensorDict({
        "observation": torch.randint(0, 10, (n, 7, 7, 3), dtype=torch.uint8),
        "action": torch.zeros(n, dtype=torch.long), "episode_step": k % 100, ("collector", "traj_ids"): k // 100,
        ("next", "observation"): torch.randint(0, 10, (n, 7, 7, 3), dtype=torch.uint8),
        ("next", "reward"): torch.zeros(n, 1), ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
    }, [n])


def torchrl_buffer() -> ReplayBuffer:
    sampler = SliceSampler(slice_len=50, traj_key=("collector", "traj_ids"), step_key="episode_step",
                           fragmented=True, strict_length=False, output_layout="batch_time")
    return ReplayBuffer(storage=LazyTensorStorage(500_000), sampler=sampler, batch_size=32 * 50)


def measure(make, fill: int, repeats: int) -> tuple[float, float]:
    """(write + sample ms, sample ms)."""
    buffer = make()
    buffer.extend(steps(fill))
    buffer.sample()
    start = time.perf_counter()
    for i in range(repeats):
        buffer.extend(steps(1, fill + i))
        buffer.sample()
    write_sample = (time.perf_counter() - start) / repeats
    start = time.perf_counter()
    for _ in range(repeats):
        buffer.sample()
    return 1000 * write_sample, 1000 * (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[10_000, 100_000, 300_000])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--no-write", action="store_true", help="print only; leave docs/benchmarks.md alone")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = []
    for fill in args.steps:
        old = measure(torchrl_buffer, fill, args.repeats)
        new = measure(lambda: SliceReplay(500_000, 50, 32), fill, args.repeats)
        ratio = old[0] / new[0]
        rows.append(f"| {fill:,} | {old[0]:.1f} | {new[0]:.1f} | {ratio:.1f}x | {old[1]:.1f} | {new[1]:.1f} |")
    section = "\n".join([
        "## DTQN's replay: sampling slices by buffer fill (`bench/dtqn_replay.py`)",
        "",
        f"32 slices x 50 steps of MiniGrid symbolic steps (100-step episodes), a 500k-step buffer, {args.threads} "
        f"torch threads, mean of {args.repeats}, milliseconds. Write + sample: one 1-step write, then a sample "
        "(DTQN's rhythm at one update per env step).",
        "",
        "| steps stored | SliceSampler: write + sample | SliceReplay: write + sample | ratio | SliceSampler: sample "
        "| SliceReplay: sample |",
        "| --- | --- | --- | --- | --- | --- |",
        *rows,
    ])
    publish("dtqn_replay", section, write=not args.no_write)


if __name__ == "__main__":
    main()
