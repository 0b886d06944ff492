"""TensorDict modules of the ELSLLM pipeline: JLP, Hopfield retrieval, the LMs, KEBSE."""
from __future__ import annotations

from elsllm_rl.modules.hopfield import HopfieldRetrieval
from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection, jl_failure_bound
from elsllm_rl.modules.kebse import make_kebse
from elsllm_rl.modules.lm import FrozenLanguageModel, IncrementalTransformer, load_hf_model

__all__ = [
    "FrozenLanguageModel",
    "HopfieldRetrieval",
    "IncrementalTransformer",
    "JohnsonLindenstraussProjection",
    "jl_failure_bound",
    "load_hf_model",
    "make_kebse",
]
