"""The Procgen encoder's update on the CPU: IMPALA CNN forward + backward, three layouts side by side.

Issue 15 measured a Procgen PPO iteration (16 envs x 128 steps, 3 epochs) at about a minute
on 2 cores, nearly all of it in the CNN's backward pass. This times one minibatch (256
observations of 3x64x64 by default: 2,048 frames / 8 minibatches) through the agents'
``ObservationEncoder`` (the IMPALA CNN, 256 features) and back, as the PPO update does,
in three ways, taking turns, the best of ``--rounds`` kept:

- contiguous (NCHW) tensors, as before;
- ``channels_last`` (NHWC) inputs, the weights as they are: what the encoder does now for
  CHW frames (``ObservationEncoder.nhwc_input``), as oneDNN's CPU convolutions prefer;
- ``channels_last`` weights and inputs;
- ``torch.compile`` of the encoder (inductor), NCHW.

Prints a table and writes it into docs/benchmarks.md.

Usage: .venv/bin/python bench/impala_cnn.py [--batch 256] [--rounds 3] [--no-doc]
"""
from __future__ import annotations

import argparse
import platform
import time

import torch
from _doc import publish

from elsllm_rl.modules.encoders import ObservationEncoder


def step_seconds(encoder, obs: torch.Tensor, channels_last: bool, repeats: int) -> float:
    """Seconds of one forward + backward of ``obs`` through ``encoder``."""
    params = list(encoder.parameters())
    x = obs.contiguous(memory_format=torch.channels_last) if channels_last else obs
    for _ in range(2):  # warm-up (and, for compile, the compilation)
        encoder(x).sum().backward()
    t0 = time.perf_counter()
    for _ in range(repeats):
        for p in params:
            p.grad = None
        encoder(x).square().mean().backward()
    return (time.perf_counter() - t0) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    torch.manual_seed(0)
    shape = (3, 64, 64)  # Procgen's (C, H, W) frames
    obs = torch.randint(0, 256, (args.batch, *shape), dtype=torch.uint8)
    def encoder(nhwc: bool) -> ObservationEncoder:
        enc = ObservationEncoder(shape, 0, 255, features=256)
        enc.nhwc_input = nhwc
        return enc

    base = encoder(False)
    variants = {"NCHW (before)": (base, False)}
    adopted = encoder(True)
    adopted.load_state_dict(base.state_dict())
    variants["channels_last input (the encoder now)"] = (adopted, False)
    last = encoder(False)
    last.load_state_dict(base.state_dict())
    variants["channels_last weights and input"] = (last.to(memory_format=torch.channels_last), True)
    compiled = encoder(False)
    compiled.load_state_dict(base.state_dict())
    try:
        variants["torch.compile"] = (torch.compile(compiled), False)
    except Exception as err:
        print(f"torch.compile unavailable: {err}")
    best: dict[str, float] = {}
    for r in range(args.rounds):
        for name, (enc, cl) in variants.items():
            try:
                s = step_seconds(enc, obs, cl, args.repeats)
            except Exception as err:
                print(f"{name}: failed ({type(err).__name__}: {err})")
                continue
            best[name] = min(best.get(name, float("inf")), s)
            print(f"round {r + 1}: {name}: {s * 1e3:,.0f} ms", flush=True)
    ref = best["NCHW (before)"]
    lines = [
        "## The Procgen encoder's update (`bench/impala_cnn.py`)",
        "",
        f"{platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}: one forward and "
        f"backward of {args.batch} Procgen frames (3x64x64, a PPO minibatch of 2,048 frames / 8) through the IMPALA "
        f"CNN encoder (16-32-32 channels, 256 features); the best of {args.rounds} rounds taken in turns, "
        f"{args.repeats} steps each, all in one run.",
        "",
        "| layout | ms per minibatch | vs NCHW |",
        "| --- | --- | --- |",
        *[f"| {name} | {s * 1e3:,.0f} | {ref / s:.2f}x |" for name, s in best.items()],
    ]
    publish("impala_cnn", "\n".join(lines), write=not args.no_doc)


if __name__ == "__main__":
    main()
