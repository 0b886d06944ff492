"""The paper's LM at its size: TransformerXL with random weights of the wt103 shape.

18 layers, d_model 1024, 16 heads of 64, d_inner 4096, a 267,735-word adaptive embedding
(cutoffs 20k/40k/200k, div_val 4); the weights are random (the checkpoint is not on this
machine), which changes no cost. For 16 envs of MiniGrid-DoorKey-5x5 (symbolic tokens of a
random policy), side by side in one run:

- the LM step (:class:`~elsllm_rl.modules.lm.transfo_xl_kernel.IncrementalTransfoXL`) once
  the memory is full, at mem_len 128 (this project's default window) and 511 (HELM's);
- the Hopfield retrieval over the 267,735 patterns (folded, dot product, beta 1): the whole
  vocabulary, with ``top_k`` (the mix over the k best rows only), and with the retrieval
  cache over the token stream of 300 steps (its hit rate said);
- the belief (retrieval + LM) in env-steps/s, from those parts, and measured end to end
  for the cache configuration at mem_len 128;
- the memory: weights, patterns, folded keys, and the per-env memory.

Writes its table into docs/benchmarks.md. ``--shape small`` runs the same code on a small
shape (a smoke test; nothing is written).

Usage: .venv/bin/python bench/transfo_xl_wt103.py [--envs 16] [--shape wt103|small] [--no-doc]
"""
from __future__ import annotations

import argparse
import platform
import time

import torch
from _doc import publish
from belief_throughput import collect_tokens
from tensordict import TensorDict

from elsllm_rl.modules import FrozenLanguageModel
from elsllm_rl.modules.hopfield import HopfieldRetrieval
from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection
from elsllm_rl.modules.lm.transfo_xl import TransfoXLConfig, TransfoXLModel

SHAPES = {
    "wt103": {"mem_lens": (128, 511), "config": TransfoXLConfig()},
    "small": {"mem_lens": (8, 16), "config": TransfoXLConfig(
        vocab_size=3000, cutoffs=[200, 400, 2000], div_val=4, d_model=64, d_embed=64, n_head=4, d_head=16,
        d_inner=128, n_layer=3, mem_len=16)},
}
STREAM = 300  # token steps the retrieval cache sees
TOP_K = 64


def random_model(config: TransfoXLConfig) -> TransfoXLModel:
    torch.manual_seed(0)
    model = TransfoXLModel(config)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "layer_norm" in name:
                p.fill_(1.0 if name.endswith("weight") else 0.0)
            else:
                p.normal_(0.0, 0.02)
    model.eval().requires_grad_(False)
    return model


def lm_step_seconds(model: TransfoXLModel, n: int, mem_len: int, measure: int) -> float:
    """Seconds per LM step of ``n`` envs once every env's memory is full."""
    lm = FrozenLanguageModel("wt103-shape", model=model, window=mem_len)
    lm.allocate(n)
    e = torch.randn(n, lm.width) * 0.02
    for _ in range(mem_len + 1):  # fill the memory
        lm.kernel.step(e)
    t0 = time.perf_counter()
    for _ in range(measure):
        lm.kernel.step(e)
    return (time.perf_counter() - t0) / measure


def retrieval_seconds(mhn: HopfieldRetrieval, tokens: torch.Tensor, steps: int) -> float:
    """Seconds per retrieval of one step's ``n`` tokens, over ``steps`` steps of the stream."""
    t0 = time.perf_counter()
    for t in range(steps):
        mhn.retrieve(tokens[:, t])
    return (time.perf_counter() - t0) / steps


def end_to_end_seconds(model, mhn, tokens, starts, mem_len: int) -> float:
    """Seconds per belief step (retrieval + LM, resets included) over the stream's last steps."""
    lm = FrozenLanguageModel("wt103-shape", model=model, window=mem_len)
    n = tokens.shape[0]
    lm.allocate(n)
    measure_from = tokens.shape[1] - 20
    t0 = 0.0
    for t in range(tokens.shape[1]):
        if t == measure_from:
            t0 = time.perf_counter()
        lm(TensorDict({"lm_input": mhn.retrieve(tokens[:, t]), "is_init": starts[:, t]}, batch_size=[n]))
    return (time.perf_counter() - t0) / 20


def mib(nbytes: float) -> str:
    return f"{nbytes / 2**20:,.0f} MiB"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--shape", choices=sorted(SHAPES), default="wt103")
    parser.add_argument("--no-doc", action="store_true")
    args = parser.parse_args()
    shape = SHAPES[args.shape]
    config: TransfoXLConfig = shape["config"]
    n = args.envs
    t0 = time.perf_counter()
    model = random_model(config)
    print(f"built the {args.shape} shape in {time.perf_counter() - t0:.0f} s", flush=True)
    tokens, starts = collect_tokens(n, STREAM)
    d_in = tokens.shape[-1]
    patterns = model.vocabulary_embeddings()
    jlp = JohnsonLindenstraussProjection(d_in, config.d_model, seed=0)

    def retrieval(**kwargs):
        return HopfieldRetrieval(patterns, 1.0, projection=jlp, in_keys=["token"], **kwargs)

    lm_seconds = {m: lm_step_seconds(model, n, m, measure=10) for m in shape["mem_lens"]}
    for m, s in lm_seconds.items():
        print(f"LM step, mem_len {m}: {s * 1e3:,.0f} ms", flush=True)
    full, top = retrieval(), retrieval(top_k=TOP_K)
    cached, cached_top = retrieval(cache_size=16384), retrieval(cache_size=16384, top_k=TOP_K)
    rates = {
        "whole vocabulary": retrieval_seconds(full, tokens, 5),
        f"top_k {TOP_K}": retrieval_seconds(top, tokens, 5),
        "retrieval cache": retrieval_seconds(cached, tokens, STREAM),
        f"cache + top_k {TOP_K}": retrieval_seconds(cached_top, tokens, STREAM),
    }
    hit_rate = cached.cache_hit_rate
    for name, s in rates.items():
        print(f"retrieval, {name}: {s * 1e3:,.1f} ms a step", flush=True)
    m0 = shape["mem_lens"][0]
    e2e = end_to_end_seconds(model, retrieval(cache_size=16384), tokens, starts, m0)
    print(f"end to end (cache, mem_len {m0}): {e2e * 1e3:,.0f} ms a step", flush=True)

    weights = sum(p.numel() for p in model.parameters()) * 4
    per_env = {m: 2 * config.n_layer * (m + 1) * config.n_head * config.d_head * 4 for m in shape["mem_lens"]}
    lines = [
        "## TransformerXL at the wt103 shape (`bench/transfo_xl_wt103.py`)",
        "",
        (
            f"{platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}; shape "
            f"`{args.shape}` ({config.n_layer} layers, d_model {config.d_model}, {config.n_head} heads, d_inner "
            f"{config.d_inner}, vocabulary {config.vocab_size:,} in {len(config.cutoffs) + 1} clusters), random "
            f"weights, {n} envs, DoorKey-5x5 symbolic tokens (d_in {d_in}) of a random policy; all in one run. "
            f"Retrieval: folded dot product, beta 1; the cache's hit rate over {STREAM} steps was {hit_rate:.1%}."
        ),
        "",
        "| retrieval | retrieval ms/step | "
        + " | ".join(f"belief env-steps/s, mem_len {m}" for m in lm_seconds)
        + " |",
        "| --- | --- | " + " | ".join("---" for _ in lm_seconds) + " |",
        "| none (LM step alone) | 0 | " + " | ".join(f"{n / s:,.0f}" for s in lm_seconds.values()) + " |",
    ]
    for name, r in rates.items():
        lines.append(
            f"| {name} | {r * 1e3:,.1f} | " + " | ".join(f"{n / (r + s):,.0f}" for s in lm_seconds.values()) + " |"
        )
    lines += [
        "",
        f"Measured end to end (retrieval cache, mem_len {m0}, resets included): {n / e2e:,.0f} env-steps/s. "
        f"LM step at a full memory: "
        + ", ".join(f"{s * 1e3:,.0f} ms (mem_len {m})" for m, s in lm_seconds.items())
        + f" for {n} envs.",
        "",
        f"Memory: weights {mib(weights)}; Hopfield patterns (the adaptive embedding of every word) "
        f"{mib(patterns.numel() * 4)}; folded keys `E P` {mib(config.vocab_size * d_in * 4)}; per env, the memory's "
        "keys and values " + ", ".join(f"{mib(b)} at mem_len {m}" for m, b in per_env.items()) + ".",
    ]
    publish("transfo_xl_wt103", "\n".join(lines), write=args.shape == "wt103" and not args.no_doc)


if __name__ == "__main__":
    main()
