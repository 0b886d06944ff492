"""Throughput of the belief computation (KEBSE with the embedded MiniLM), incremental vs recompute.

For 16 and 64 envs and windows 64, 128 and 256, on real MiniGrid-DoorKey-5x5 tokens
(symbolic view, random policy, episode resets included), side by side in one run:

- incremental: ``make_kebse`` as ``BeliefTransform`` runs it (one new token per env per
  step into per-env KV caches, window re-encodes included), with and without the
  retrieval cache;
- recompute: the naive path, a full causal pass of the Hugging Face model over the last
  ``W`` aligned tokens of every env at every step.

Also prints the FLOP floor of this machine: FLOPs per env-step over the measured GEMM
throughput at the step's own shapes. Writes the table into docs/benchmarks.md.

Usage: .venv/bin/python bench/belief_throughput.py [--envs 16 64] [--windows 64 128 256]
"""
from __future__ import annotations

import argparse
import platform
import time

import torch
from tensordict import TensorDict

from _doc import write_section

from elsllm_rl.envs import make_env
from elsllm_rl.modules import FrozenLanguageModel, IncrementalTransformer, make_kebse



def collect_tokens(num_envs: int, steps: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    env = make_env("DoorKey-5x5", num_envs=num_envs, seed=seed, obs_mode="symbolic")
    data = env.rollout(steps, break_when_any_done=False)
    done = data["next", "done"].squeeze(-1)
    starts = torch.zeros_like(done)
    starts[:, 0] = True
    starts[:, 1:] = done[:, :-1]
    return data["token"], starts


def time_incremental(kebse, tokens, starts, warmup: int, measure: int) -> float:
    """Seconds per step over ``measure`` steps after ``warmup`` steps."""
    lm = kebse[-1]
    n = tokens.shape[0]
    lm.allocate(n)

    def step(t):
        kebse(TensorDict({"token": tokens[:, t], "is_init": starts[:, t]}, batch_size=[n]))

    for t in range(warmup):
        step(t)
    t0 = time.perf_counter()
    for t in range(warmup, warmup + measure):
        step(t)
    return (time.perf_counter() - t0) / measure


@torch.no_grad()
def time_recompute(kebse, tokens, window: int, steps: int) -> float:
    """Seconds per step of the naive path at a full window."""
    lm: FrozenLanguageModel = kebse[-1]
    retrieval = kebse[:-1]
    n = tokens.shape[0]
    aligned = []
    for t in range(window):
        td = retrieval(TensorDict({"token": tokens[:, t]}, batch_size=[n]))
        aligned.append(td["lm_input"])
    context = torch.stack(aligned, 1)
    lm.sequence(context)  # warm-up
    t0 = time.perf_counter()
    for t in range(window, window + steps):
        td = retrieval(TensorDict({"token": tokens[:, t]}, batch_size=[n]))
        context = torch.cat([context[:, 1:], td["lm_input"][:, None]], 1)
        lm.sequence(context)
    return (time.perf_counter() - t0) / steps


def gemm_gflops(m: int, k: int, n: int, reps: int = 30) -> float:
    a, b = torch.randn(m, k), torch.randn(k, n)
    for _ in range(3):
        a @ b
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * m * k * n * reps / (time.perf_counter() - t0) / 1e9


def flops_per_env_step(lm: FrozenLanguageModel, token_dim: int, vocab: int, window: int, folded: bool) -> float:
    kernel: IncrementalTransformer = lm.kernel
    d = lm.width
    keep = kernel.keep
    avg_context = (window + keep) / 2
    lm_flops = IncrementalTransformer.flops_per_token(kernel.weights, int(avg_context))
    reencode = keep / (window - keep) * IncrementalTransformer.flops_per_token(kernel.weights, keep // 2)
    scores = 2 * vocab * (token_dim if folded else d) + (0 if folded else 2 * d * token_dim)
    mix = 2 * vocab * d
    return lm_flops + reencode + scores + mix


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[16, 64])
    parser.add_argument("--windows", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--beta", type=float, default=1.0)
    parser.add_argument("--recompute-steps", type=int, default=3)
    parser.add_argument("--no-doc", action="store_true", help="print only, do not write docs/benchmarks.md")
    args = parser.parse_args()

    threads = torch.get_num_threads()
    max_w = max(args.windows)
    steps = 2 * max_w + args.recompute_steps + 1
    print(f"collecting {steps} steps of DoorKey-5x5 tokens for {max(args.envs)} envs ...", flush=True)
    all_tokens, all_starts = collect_tokens(max(args.envs), steps)
    token_dim = all_tokens.shape[-1]

    rows = []
    for window in args.windows:
        lm = FrozenLanguageModel("minilm", window=window)
        for n in args.envs:
            tokens, starts = all_tokens[:n], all_starts[:n]
            keep = lm.kernel.keep
            # warm-up: fill the window once; measure one full re-encode cycle (W - keep steps)
            measure = window - keep
            cached = make_kebse(token_dim, lm, args.beta, retrieval_cache=16384)
            uncached = make_kebse(token_dim, lm, args.beta, retrieval_cache=0)
            t_cached = time_incremental(cached, tokens, starts, window, measure)
            hit_rate = cached[0].cache_hit_rate
            t_inc = time_incremental(uncached, tokens, starts, window, measure)
            t_rec = time_recompute(uncached, tokens, window, args.recompute_steps)
            folded = uncached[0].folded
            flops = flops_per_env_step(lm, token_dim, lm.input_embeddings.shape[0], window, folded)
            rows.append(
                dict(
                    window=window, envs=n, rec=n / t_rec, inc=n / t_inc, cached=n / t_cached,
                    hit=hit_rate, ratio=t_rec / t_inc, ratio_cached=t_rec / t_cached, mflops=flops / 1e6,
                )
            )
            r = rows[-1]
            print(
                f"W={window:4d} envs={n:3d}: recompute {r['rec']:8.1f}/s | incremental {r['inc']:7.1f}/s "
                f"({r['ratio']:.0f}x) | +cache {r['cached']:7.1f}/s ({r['ratio_cached']:.0f}x, hits {hit_rate:.0%})",
                flush=True,
            )

    # FLOP floor at the step's own GEMM shapes (64 envs): LM linear layers and the retrieval.
    n = max(args.envs)
    g_lm = gemm_gflops(n, 384, 1536)
    g_ret = gemm_gflops(n, token_dim, 30522)
    g_mix = gemm_gflops(n, 30522, 384)
    g_big = gemm_gflops(1024, 1024, 1024)
    g_step = (g_lm + g_ret + g_mix) / 3

    lines = [
        "## Belief throughput (`bench/belief_throughput.py`)",
        "",
        f"Machine: {platform.machine()}, {threads} torch threads, torch {torch.__version__}. Embedded MiniLM-L6 "
        f"(384 wide, 6 layers, 30,522-word vocabulary), beta={args.beta}, dot-product retrieval, "
        f"DoorKey-5x5 symbolic tokens (d_in={token_dim}, folded retrieval), random policy. env-steps/s of the "
        "belief alone (no env stepping). Incremental: steady state over one re-encode cycle "
        "(W - keep steps, keep = W/4, the default) after the window has filled. Recompute: the Hugging Face model's "
        "full causal "
        "pass over the last W tokens of every env, every step.",
        "",
        "| W | envs | recompute env-steps/s | incremental env-steps/s | incremental/recompute "
        "| incremental + retrieval cache env-steps/s | cache hit rate | FLOP per env-step (M) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['window']} | {r['envs']} | {r['rec']:.1f} | {r['inc']:.0f} | {r['ratio']:.0f}x | "
            f"{r['cached']:.0f} ({r['ratio_cached']:.0f}x) | {r['hit']:.0%} | {r['mflops']:.1f} |"
        )
    floor_rows = [r for r in rows if r["envs"] == n]
    lines += [
        "",
        f"GEMM throughput measured here: {g_big:.0f} GFLOP/s at 1024^3; at the step's shapes with {n} envs "
        f"{g_lm:.0f} (LM feed-forward {n}x384x1536), {g_ret:.0f} (retrieval scores {n}x{token_dim}x30522), "
        f"{g_mix:.0f} (retrieval mix {n}x30522x384) GFLOP/s.",
        "",
        "FLOP floor (FLOPs per env-step / mean GEMM throughput at those shapes, no retrieval cache): "
        + ", ".join(f"W={r['window']}: {g_step * 1e3 / r['mflops']:.0f} env-steps/s" for r in floor_rows)
        + ".",
    ]
    section = "\n".join(lines)
    print()
    print(section)
    if not args.no_doc:
        write_section("belief_throughput", section)
    r128 = next((r for r in rows if r["window"] == 128 and r["envs"] == 64), rows[-1])
    best = max(r128["inc"], r128["cached"])
    ratio = r128["ratio_cached"] if r128["cached"] >= r128["inc"] else r128["ratio"]
    print(
        f"incremental/recompute at W={r128['window']}, {r128['envs']} envs: {ratio:.0f}x; "
        f"incremental {best:.0f} env-steps/s"
    )


if __name__ == "__main__":
    main()
