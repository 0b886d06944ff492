"""Feature sets a probe compares: beliefs of frozen LMs, the current token, frame stacks.

Every feature set is a function of the recorded token sequences
(:class:`~elsllm_rl.probes.data.ProbeData`), so one collection serves them all:
a belief is recomputed by running the KEBSE (projection, Hopfield retrieval, frozen LM)
over each env's tokens in order, with its context emptied at every episode start, exactly
as :class:`~elsllm_rl.transforms.BeliefTransform` computes it during training.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict

from elsllm_rl.probes.data import ProbeData

__all__ = ["BELIEF_GRID", "FeatureSpec", "compute_features", "default_feature_specs"]

logger = logging.getLogger(__name__)

#: beta values and LM layers of the heatmap (MiniLM has 6 layers)
BELIEF_GRID = {"beta": (0.0, 1.0, 10.0, math.inf), "layer": (1, 2, 3, 4, 5, 6)}


@dataclass(frozen=True)
class FeatureSpec:
    """One feature set.

    Attributes:
        name: its label in tables.
        kind: ``"token"`` (the current token), ``"stack"`` (the last ``k`` tokens of the
            episode, zero before its start), ``"belief"`` (a KEBSE belief) or
            ``"token+belief"`` (the current token beside a belief: what ELSLLM's heads read,
            less the CNN).
        options: ``k`` for a stack; for a belief ``lm``, ``beta``, ``jlp_scale``,
            ``similarity``, ``layer``, ``random_weights`` (the LM's architecture with fresh
            random weights: TrainLLM's start), ``observation_only`` (HELM's token, no
            action) and ``window``.
    """

    name: str
    kind: str
    options: dict = field(default_factory=dict)

    def __hash__(self) -> int:
        return hash((self.name, self.kind, tuple(sorted(self.options.items()))))


_ELSLLM = {"lm": "minilm", "beta": 1.0, "jlp_scale": "paper", "similarity": "dot", "layer": -1}
_HELM = {"lm": "minilm", "beta": 10.0, "jlp_scale": "jl", "similarity": "cosine", "layer": -1, "observation_only": True}


def default_feature_specs(lm: str = "minilm", grid: bool = True, num_layers: int = 6) -> list[FeatureSpec]:
    """The feature sets of issue 13: memory-free token, frame stacks of 4 and 16, ELSLLM's
    belief (beta 1, the paper's projection scale, last layer), the same with random LM
    weights, HELM's belief, the token beside ELSLLM's belief, the ``jl`` scale and, with
    ``grid``, every beta of :data:`BELIEF_GRID` at every layer (the heatmap).

    Examples:
        >>> [s.name for s in default_feature_specs(grid=False)][:3]
        ['token (memory-free)', 'frame stack k=4', 'frame stack k=16']
        >>> len(default_feature_specs())  # 8 + 4 betas x 6 layers, less ELSLLM h_t itself
        31
    """
    elsllm = {**_ELSLLM, "lm": lm}
    specs = [
        FeatureSpec("token (memory-free)", "token"),
        FeatureSpec("frame stack k=4", "stack", {"k": 4}),
        FeatureSpec("frame stack k=16", "stack", {"k": 16}),
        FeatureSpec("ELSLLM h_t", "belief", elsllm),
        FeatureSpec("ELSLLM h_t, random LM weights", "belief", {**elsllm, "random_weights": True}),
        FeatureSpec("HELM h_t", "belief", {**_HELM, "lm": lm}),
        FeatureSpec("token + ELSLLM h_t", "token+belief", elsllm),
        FeatureSpec("ELSLLM h_t, jl scale", "belief", {**elsllm, "jlp_scale": "jl"}),
    ]
    if grid:
        for beta in BELIEF_GRID["beta"]:
            for layer in range(1, num_layers + 1):
                if beta == 1.0 and layer == num_layers:
                    continue  # ELSLLM h_t itself
                specs.append(FeatureSpec(f"h_t beta={beta:g} layer={layer}", "belief",
                                         {**elsllm, "beta": beta, "layer": layer}))
    return specs


def _stack(tokens: torch.Tensor, episode: torch.Tensor, k: int) -> torch.Tensor:
    """``(N, T, k * d)``: tokens ``t-k+1..t`` of the same episode, oldest first, zeros before it."""
    n, t, _ = tokens.shape
    parts = []
    for lag in range(k - 1, -1, -1):
        shifted = torch.zeros_like(tokens)
        same = torch.zeros(n, t, dtype=torch.bool)
        if lag < t:
            shifted[:, lag:] = tokens[:, : t - lag]
            same[:, lag:] = episode[:, lag:] == episode[:, : t - lag]
        parts.append(shifted * same.unsqueeze(-1))
    return torch.cat(parts, -1)


@torch.no_grad()
def belief_features(data: ProbeData, options: dict, seed: int = 0) -> torch.Tensor:
    """``(N, T, d_emb)`` beliefs of the recorded tokens under the KEBSE ``options``."""
    from elsllm_rl.modules.kebse import make_kebse
    from elsllm_rl.modules.lm.language_model import FrozenLanguageModel
    from elsllm_rl.modules.lm.loading import build_random_lm

    tokens = data.observation_tokens if options.get("observation_only") else data.tokens
    # fresh weights, of another seed than the tiny test LMs' own random initialisation
    model = build_random_lm(options["lm"], seed=seed + 1) if options.get("random_weights") else None
    if model is not None:
        model.requires_grad_(False)
    lm = FrozenLanguageModel(options["lm"], window=options.get("window"), layer=options.get("layer", -1), seed=seed,
                             model=model, start_cache=0)
    kebse = make_kebse(
        tokens.shape[-1], lm, float(options["beta"]), jlp_scale=options.get("jlp_scale", "paper"),
        similarity=options.get("similarity", "dot"), retrieval_cache=16384, seed=seed,
    )
    n, t, _ = tokens.shape
    lm.allocate(n)
    out = torch.empty(n, t, lm.width)
    for step in range(t):
        td = TensorDict({"token": tokens[:, step], "is_init": data.is_init[:, step]}, batch_size=[n])
        out[:, step] = kebse(td).get("belief")
    return out


def compute_features(data: ProbeData, spec: FeatureSpec, seed: int = 0, cache: dict | None = None) -> torch.Tensor:
    """``(N, T, D)`` features of ``spec`` for every recorded step.

    ``cache`` (a dict the caller keeps) remembers beliefs by their options, so a belief
    used by two feature sets (``ELSLLM h_t`` and ``token + ELSLLM h_t``) runs once.

    Examples:
        >>> from elsllm_rl.probes.data import collect_probe_data
        >>> data = collect_probe_data("DoorKey-5x5", num_envs=2, steps=5, env_options={"obs_mode": "symbolic"})
        >>> compute_features(data, FeatureSpec("stack", "stack", {"k": 4})).shape
        torch.Size([2, 5, 616])
        >>> spec = FeatureSpec("h", "belief", {"lm": "tiny", "beta": 1.0, "window": 8})
        >>> compute_features(data, spec).shape
        torch.Size([2, 5, 32])
    """
    def belief() -> torch.Tensor:
        key = tuple(sorted(spec.options.items()))
        if cache is None:
            return belief_features(data, spec.options, seed)
        if key not in cache:
            cache[key] = belief_features(data, spec.options, seed)
        return cache[key]

    if spec.kind == "token":
        return data.tokens
    if spec.kind == "stack":
        return _stack(data.tokens, data.episode, int(spec.options["k"]))
    if spec.kind == "belief":
        return belief()
    if spec.kind == "token+belief":
        return torch.cat([data.tokens, belief()], -1)
    raise ValueError(f"unknown feature kind {spec.kind!r}; accepted: token, stack, belief, token+belief")
