"""Frozen language-model backbones."""
from __future__ import annotations

from elsllm_rl.modules.lm.frozen import FrozenLanguageModel
from elsllm_rl.modules.lm.incremental import IncrementalTransformer, TransformerWeights
from elsllm_rl.modules.lm.loading import SUPPORTED_MODEL_TYPES, load_hf_model, minilm_path, resolve_lm
from elsllm_rl.modules.lm.sequence import context_lengths, recompute_over_slices

__all__ = [
    "FrozenLanguageModel",
    "IncrementalTransformer",
    "SUPPORTED_MODEL_TYPES",
    "TransformerWeights",
    "context_lengths",
    "load_hf_model",
    "minilm_path",
    "recompute_over_slices",
    "resolve_lm",
]
