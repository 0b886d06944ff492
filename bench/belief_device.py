"""Belief env-steps/s on the CPU and on a GPU, side by side in one run (issue 12's GPU table).

The frozen belief (embedded MiniLM, W=128, the retrieval cache on, DoorKey-5x5 symbolic
tokens of a random policy) stepped for one window re-encode cycle after the window filled,
on the CPU and on ``--device``, at growing env counts: where the step cost is nearly flat in
the number of envs (a GPU), 256 envs and more make the belief cheap per env-step. The
tokens are made on the CPU and each step's belief comes back to it, as in training
(``BeliefTransform(device=...)``); GPU times are synchronised.

Run it where a GPU is present (``torch.cuda.is_available()``); it writes its table into
docs/benchmarks.md with the GPU's name. ``--device cpu`` runs the same code twice on the
CPU (a smoke test of the script; nothing is written then).

Usage: .venv/bin/python bench/belief_device.py [--device cuda] [--envs 16 64 256 1024] [--no-doc]
"""
from __future__ import annotations

import argparse
import platform
import time

import torch
from _doc import publish
from belief_throughput import collect_tokens
from tensordict import TensorDict

from elsllm_rl.device import resolve_device
from elsllm_rl.modules import FrozenLanguageModel, make_kebse

WINDOW = 128
DTYPES = {"cpu": ("float32",), "cuda": ("float32", "bfloat16")}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def step_rate(
    device: torch.device, lm_dtype: str, tokens: torch.Tensor, starts: torch.Tensor, steps: range, window: int
) -> float:
    """env-steps/s of the belief on ``device`` over ``steps`` (tokens and beliefs on the CPU)."""
    lm = FrozenLanguageModel("minilm", window=window, lm_dtype=lm_dtype, device=device)
    kebse = make_kebse(tokens.shape[-1], lm, 1.0, retrieval_cache=16384)
    n = tokens.shape[0]
    lm.allocate(n)
    t0 = 0.0
    for t in range(steps.stop):
        if t == steps.start:
            _sync(device)
            t0 = time.perf_counter()
        td = TensorDict({"token": tokens[:, t].to(device), "is_init": starts[:, t].to(device)}, batch_size=[n])
        kebse(td)["belief"].cpu()
    _sync(device)
    return n * len(steps) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda", help="the accelerator to compare with the CPU (default cuda)")
    parser.add_argument("--envs", type=int, nargs="+", default=[16, 64, 256, 1024])
    parser.add_argument("--window", type=int, default=WINDOW, help=argparse.SUPPRESS)  # smaller for smoke tests
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    device = resolve_device(args.device)
    window = args.window
    keep = window // 4
    timing = range(window, 2 * window - keep)  # one re-encode cycle after the window filled
    tokens_all, starts_all = collect_tokens(max(args.envs), timing.stop)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu"

    rows = []
    for n in args.envs:
        tokens, starts = tokens_all[:n], starts_all[:n]
        rates = {"CPU float32": step_rate(torch.device("cpu"), "float32", tokens, starts, timing, window)}
        for dtype in DTYPES[device.type]:
            rates[f"{device} {dtype}"] = step_rate(device, dtype, tokens, starts, timing, window)
        rows.append((n, rates))
        print(f"{n} envs: " + " | ".join(f"{k} {v:,.0f}/s" for k, v in rates.items()), flush=True)

    names = list(rows[0][1])
    lines = [
        "## The belief on a GPU (`bench/belief_device.py`)",
        "",
        f"Device: {name}; CPU: {platform.machine()}, {torch.get_num_threads()} torch threads; torch "
        f"{torch.__version__}. Embedded MiniLM, W={window}, keep={keep}, beta=1, retrieval cache on, DoorKey-5x5 "
        "symbolic tokens of a random policy, moved to the device and the beliefs back each step. env-steps/s of "
        "the belief alone over one re-encode cycle after the window filled, all in one run.",
        "",
        "| envs | " + " | ".join(names) + " | " + " | ".join(f"{k} / CPU" for k in names[1:]) + " |",
        "| --- | " + " | ".join("---" for _ in names) + " | " + " | ".join("---" for _ in names[1:]) + " |",
    ]
    for n, r in rows:
        base = r["CPU float32"]
        lines.append(
            f"| {n} | " + " | ".join(f"{r[k]:,.0f}" for k in names)
            + " | " + " | ".join(f"{r[k] / base:.1f}x" for k in names[1:]) + " |"
        )
    publish("belief_device", "\n".join(lines), write=device.type != "cpu" and not args.no_doc)


if __name__ == "__main__":
    main()
