"""The belief step's kernels and precisions side by side, and the reduced precisions' fidelity.

In one process, on real MiniGrid-DoorKey-5x5 tokens (symbolic view, random policy,
episode resets included), with the embedded MiniLM at W=128 and the retrieval cache on:

- ``reference``: the general causal pass run for one token (the kernel before issue 12);
- ``decode``: the one-token kernel (pre-transposed linears, contiguous KV writes), float32;
- ``decode`` with ``lm_dtype=bfloat16`` and ``lm_dtype=int8``.

Each is timed over one re-encode cycle after the window has filled, twice, interleaved
(the better of the two is kept), so machine noise hits every variant alike. Then the
fidelity: the cosine similarity between the float32 belief and each reduced-precision
belief over 10,000 env-steps of real episodes (16 envs x 625 steps, the same tokens).
Writes both tables into docs/benchmarks.md.

Usage: .venv/bin/python bench/belief_kernels.py [--envs 16 64] [--no-doc]
"""
from __future__ import annotations

import argparse
import platform
import time

import torch
from tensordict import TensorDict

from _doc import publish
from _general_pass import use_general_pass
from belief_throughput import collect_tokens

from elsllm_rl.modules import FrozenLanguageModel, make_kebse
from elsllm_rl.modules.lm.decode_linear import cpu_supports_bf16

WINDOW = 128
VARIANTS = {  # name: FrozenLanguageModel options ("general pass": the step before issue 12)
    "reference": {"general pass": True},
    "decode": {},
    "decode bf16": {"lm_dtype": "bfloat16"},
    "decode int8": {"lm_dtype": "int8"},
}


def build(options: dict, token_dim: int):
    options = dict(options)
    general = options.pop("general pass", False)
    lm = FrozenLanguageModel("minilm", window=WINDOW, **options)
    if general:
        use_general_pass(lm.kernel)
    return make_kebse(token_dim, lm, 1.0, retrieval_cache=16384)


def run(kebse, tokens, starts, steps: range) -> tuple[float, torch.Tensor]:
    """Seconds per step over ``steps`` (after stepping up to their start) and the beliefs."""
    n = tokens.shape[0]
    kebse[-1].allocate(n)
    out = []
    t0 = 0.0
    for t in range(steps.stop):
        if t == steps.start:
            t0 = time.perf_counter()
        td = kebse(TensorDict({"token": tokens[:, t], "is_init": starts[:, t]}, batch_size=[n]))
        out.append(td["belief"])
    return (time.perf_counter() - t0) / len(steps), torch.stack(out, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[16, 64])
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    keep = WINDOW // 4
    fidelity_steps = 625
    steps = max(2 * WINDOW, fidelity_steps)
    tokens_all, starts_all = collect_tokens(max(max(args.envs), 16), steps)
    token_dim = tokens_all.shape[-1]
    timing = range(WINDOW, 2 * WINDOW - keep)  # one re-encode cycle after the window filled

    rows = []
    for n in args.envs:
        tokens, starts = tokens_all[:n], starts_all[:n]
        best = {}
        for _ in range(2):
            for name, options in VARIANTS.items():
                dt, _ = run(build(options, token_dim), tokens, starts, timing)
                best[name] = min(best.get(name, float("inf")), dt)
        rows.append((n, {name: n / dt for name, dt in best.items()}))
        print(f"{n} envs: " + " | ".join(f"{k} {v:.0f}/s" for k, v in rows[-1][1].items()), flush=True)

    tokens, starts = tokens_all[:16], starts_all[:16]
    full = range(0, fidelity_steps)
    _, ref = run(build(VARIANTS["decode"], token_dim), tokens, starts, full)
    _, old = run(build(VARIANTS["reference"], token_dim), tokens, starts, full)
    fidelity = {"reference": torch.nn.functional.cosine_similarity(old, ref, dim=-1)}
    exact = float((old - ref).abs().max())
    for name in ("decode bf16", "decode int8"):
        _, low = run(build(VARIANTS[name], token_dim), tokens, starts, full)
        fidelity[name] = torch.nn.functional.cosine_similarity(low, ref, dim=-1)

    names = list(VARIANTS)
    lines = [
        "## Belief step kernels and precisions (`bench/belief_kernels.py`)",
        "",
        f"Machine: {platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}, "
        f"bf16 instructions: {'yes' if cpu_supports_bf16() else 'no'}. Embedded MiniLM, W={WINDOW}, keep={keep}, "
        "beta=1, retrieval cache on, DoorKey-5x5 symbolic tokens of a random policy. env-steps/s of the belief alone "
        "over one re-encode cycle after the window filled; each variant timed twice, interleaved, the better kept. "
        "`reference` is the kernel before issue 12 (the general causal pass for one token).",
        "",
        "| envs | " + " | ".join(names) + " | decode / reference | bf16 / reference | int8 / reference |",
        "| --- | " + " | ".join("---" for _ in names) + " | --- | --- | --- |",
    ]
    for n, r in rows:
        lines.append(
            f"| {n} | " + " | ".join(f"{r[k]:.0f}" for k in names)
            + f" | {r['decode'] / r['reference']:.2f}x | {r['decode bf16'] / r['reference']:.2f}x"
            f" | {r['decode int8'] / r['reference']:.2f}x |"
        )
    lines += [
        "",
        f"Fidelity over {16 * fidelity_steps:,} env-steps (16 envs x {fidelity_steps} steps of real episodes, "
        "resets and window re-encodes included): cosine similarity of each belief to the float32 `decode` belief.",
        "",
        "| variant | mean cosine | minimum cosine | steps below 0.99 |",
        "| --- | --- | --- | --- |",
    ]
    for name, cos in fidelity.items():
        lines.append(f"| {name} | {cos.mean():.6f} | {cos.min():.6f} | {int((cos < 0.99).sum())} |")
    lines += ["", f"`reference` vs `decode`: largest absolute difference {exact:.1e} (float rounding)."]
    publish("belief_kernels", "\n".join(lines), write=not args.no_doc)


if __name__ == "__main__":
    main()
