"""What checkpointing DTQN's replay buffer costs: its size, the write and the resume, by fill.

A DTQN checkpoint keeps the replay buffer's filled steps (``replay_state``), so a resumed
run samples from all it had collected. This measures, for buffers of MiniGrid symbolic
steps (the fields the DTQN loop stores), the checkpoint's size, the time of
``save_checkpoint`` (best and worst of ``--repeats``: the first write of a size is the
slow one) and of loading it and refilling an empty buffer. The loop checkpoints every
``checkpoint_every`` iterations (10: 5,120 frames at DTQN's 16 envs x 32 steps).

Usage: .venv/bin/python bench/dtqn_checkpoint.py [--steps 50000 300000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import pathlib
import tempfile
import time

import torch
from _doc import publish
from tensordict import TensorDict

from elsllm_rl.run.checkpoint import save_checkpoint
from elsllm_rl.training.slice_replay import load_replay, make_slice_buffer, replay_state


def filled_buffer(steps: int):
    """A 500k-step DTQN buffer holding ``steps`` steps of 7x7x3 symbolic observations."""
    buffer = make_slice_buffer(500_000, 50, 32)
    buffer.extend(TensorDict({
        "observation": torch.randint(0, 10, (steps, 7, 7, 3), dtype=torch.uint8),
        "action": torch.zeros(steps, dtype=torch.long), "episode_step": torch.arange(steps) % 100,
        ("collector", "traj_ids"): torch.arange(steps) // 100,
        ("next", "observation"): torch.randint(0, 10, (steps, 7, 7, 3), dtype=torch.uint8),
        ("next", "reward"): torch.zeros(steps, 1), ("next", "terminated"): torch.zeros(steps, 1, dtype=torch.bool),
        ("next", "done"): torch.zeros(steps, 1, dtype=torch.bool),
    }, [steps]))
    return buffer


def measure(steps: int, repeats: int) -> tuple[float, float, float, float]:
    """(MB, fastest write s, slowest write s, load and refill s)."""
    buffer = filled_buffer(steps)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = pathlib.Path(tmp)
        writes = []
        for _ in range(repeats):
            start = time.perf_counter()
            save_checkpoint(run_dir, {"replay": replay_state(buffer)})
            writes.append(time.perf_counter() - start)
        size = (run_dir / "checkpoint.pt").stat().st_size / 1e6
        start = time.perf_counter()
        state = torch.load(run_dir / "checkpoint.pt", weights_only=False)
        load_replay(make_slice_buffer(500_000, 50, 32), state["replay"])
        load = time.perf_counter() - start
    return size, min(writes), max(writes), load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", nargs="+", type=int, default=[50_000, 300_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    if any(s <= 0 for s in args.steps) or args.repeats < 1:
        raise SystemExit(f"--steps must be positive and --repeats at least 1, got {args.steps}, {args.repeats}")
    torch.set_num_threads(1)
    lines = [
        "## DTQN's replay buffer in its checkpoint (`bench/dtqn_checkpoint.py`)",
        "",
        (
            f"MiniGrid symbolic steps, one torch thread; write: `save_checkpoint` of the replay state, fastest "
            f"and slowest of {args.repeats}; resume: load and refill an empty buffer."
        ),
        "",
        "| steps in the buffer | checkpoint MB | write s (fastest-slowest) | resume s |",
        "| --- | --- | --- | --- |",
    ]
    for steps in args.steps:
        size, fast, slow, load = measure(steps, args.repeats)
        lines.append(f"| {steps:,} | {size:.0f} | {fast:.2f}-{slow:.2f} | {load:.2f} |")
    publish("dtqn_checkpoint", "\n".join(lines), write=not args.no_doc)


if __name__ == "__main__":
    main()
