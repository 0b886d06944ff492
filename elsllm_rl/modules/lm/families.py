"""One adapter per model family: what the LM module needs of a model, in one place.

An adapter builds the family's incremental kernel from a model, reads its weights again
(after training, or on another device), runs the full causal pass over a sequence (the
reference the kernel equals, and the learner's pass over stored slices) and gives the
vocabulary's input embeddings (the Hopfield retrieval's patterns).
"""
from __future__ import annotations

import logging

import torch

from elsllm_rl.modules.lm.transfo_xl import TransfoXLModel
from elsllm_rl.modules.lm.transfo_xl_kernel import IncrementalTransfoXL, TransfoXLWeights
from elsllm_rl.modules.lm.transformer import IncrementalTransformer, TransformerWeights
from elsllm_rl.modules.lm.window import WindowSchedule

__all__ = ["DEFAULT_WINDOW", "LMFamily", "TransfoXLFamily", "TransformerFamily", "family_of"]

logger = logging.getLogger(__name__)

#: the context bound used when none is given (clamped to the model's position limit)
DEFAULT_WINDOW = 128


class TransformerFamily:
    """BERT, RoBERTa (post-LN) and GPT-2 (pre-LN): absolute positions, a re-encoded window."""

    name = "transformer"

    def kernel(self, model: torch.nn.Module, window: int | None, keep: int | None, layer: int, start_cache: int,
               lm_dtype: str) -> IncrementalTransformer:
        weights = TransformerWeights.from_hf(model)
        if window is None:
            window = min(DEFAULT_WINDOW, weights.max_positions)
            if window < DEFAULT_WINDOW:
                logger.info("window=%d: the default %d exceeds the model's %d positions", window, DEFAULT_WINDOW,
                            window)
        return IncrementalTransformer(weights, window, keep, layer, start_cache=start_cache, lm_dtype=lm_dtype)

    def weights(self, model: torch.nn.Module) -> TransformerWeights:
        return TransformerWeights.from_hf(model)

    def schedule(self, kernel: IncrementalTransformer) -> WindowSchedule:
        return kernel.schedule

    def layers(self, model: torch.nn.Module) -> int:
        return int(model.config.num_hidden_layers)

    def sequence(self, model: torch.nn.Module, embeddings: torch.Tensor, layer: int, window: int) -> torch.Tensor:
        out = model(inputs_embeds=embeddings, output_hidden_states=True, use_cache=False)
        return out.last_hidden_state if layer == self.layers(model) else out.hidden_states[layer]

    def vocabulary(self, model: torch.nn.Module) -> torch.Tensor:
        return model.get_input_embeddings().weight


class TransfoXLFamily:
    """TransformerXL: relative positions and a sliding segment memory (``window`` is ``mem_len``)."""

    name = "transfo-xl"

    def kernel(self, model: TransfoXLModel, window: int | None, keep: int | None, layer: int, start_cache: int,
               lm_dtype: str) -> IncrementalTransfoXL:
        if keep is not None:
            raise ValueError(
                f"keep={keep}: a TransfoXL LM has no window re-encode (its memory slides); leave keep unset"
            )
        if window is None:
            window = min(DEFAULT_WINDOW, model.config.mem_len)
        return IncrementalTransfoXL(self.weights(model), window, layer, start_cache=start_cache, lm_dtype=lm_dtype)

    def weights(self, model: TransfoXLModel) -> TransfoXLWeights:
        return TransfoXLWeights.from_model(model)

    def schedule(self, kernel: IncrementalTransfoXL) -> None:
        """No re-encode schedule: the memory slides."""
        return None

    def layers(self, model: TransfoXLModel) -> int:
        return int(model.config.n_layer)

    def sequence(self, model: TransfoXLModel, embeddings: torch.Tensor, layer: int, window: int) -> torch.Tensor:
        # from an empty memory, each token seeing the window before it
        out = model(embeddings, output_hidden_states=True, band=True, mem_len=window)
        return out.last_hidden_state if layer == self.layers(model) else out.hidden_states[layer]

    def vocabulary(self, model: TransfoXLModel) -> torch.Tensor:
        """The adaptive embedding of every vocabulary id (each cluster's rows through its
        projection, times ``sqrt(d_model)``), as HELM takes them
        (``model.word_emb(arange(n_token))``): what the first layer reads for each word."""
        return model.vocabulary_embeddings()


#: the adapter type of any family
LMFamily = TransformerFamily | TransfoXLFamily


def family_of(model: torch.nn.Module) -> LMFamily:
    """The adapter of ``model``'s family (the one place that tells the families apart).

    Examples:
        >>> from elsllm_rl.modules.lm.loading import load_hf_model
        >>> family_of(load_hf_model("tiny")).name
        'transformer'
    """
    return TransfoXLFamily() if isinstance(model, TransfoXLModel) else TransformerFamily()
