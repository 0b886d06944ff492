"""Language-model backbones run one token per env per call: the kernels of each model
family (by composition of a KV cache, a start cache and the step's linear layers), the
module that drives them, and the pass over stored slices."""
from __future__ import annotations

from elsllm_rl.modules.lm.caches import KVCache, StartCache
from elsllm_rl.modules.lm.decode_linear import LM_DTYPES, DecodeLinear
from elsllm_rl.modules.lm.families import TransformerFamily, TransfoXLFamily, family_of
from elsllm_rl.modules.lm.language_model import FrozenLanguageModel, LanguageModel, TrainableLanguageModel
from elsllm_rl.modules.lm.loading import SUPPORTED_MODEL_TYPES, build_random_lm, load_hf_model, minilm_path, resolve_lm
from elsllm_rl.modules.lm.protocol import IncrementalLM
from elsllm_rl.modules.lm.sequence import recompute_over_slices
from elsllm_rl.modules.lm.transfo_xl import TransfoXLConfig, TransfoXLModel, load_transfo_xl
from elsllm_rl.modules.lm.transfo_xl_kernel import IncrementalTransfoXL, TransfoXLWeights
from elsllm_rl.modules.lm.transformer import IncrementalTransformer, TransformerWeights
from elsllm_rl.modules.lm.window import WindowSchedule

__all__ = [
    "LM_DTYPES", "SUPPORTED_MODEL_TYPES", "DecodeLinear", "FrozenLanguageModel", "IncrementalLM",
    "IncrementalTransfoXL", "IncrementalTransformer", "KVCache", "LanguageModel", "StartCache",
    "TrainableLanguageModel", "TransfoXLConfig", "TransfoXLFamily", "TransfoXLModel", "TransfoXLWeights",
    "TransformerFamily", "TransformerWeights", "WindowSchedule", "build_random_lm", "family_of", "load_hf_model",
    "load_transfo_xl", "minilm_path", "recompute_over_slices", "resolve_lm",
]
