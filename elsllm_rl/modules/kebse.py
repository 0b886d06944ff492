"""KEBSE: token -> JLP -> Hopfield retrieval -> frozen LM, as one TensorDictSequential."""
from __future__ import annotations

import os

import torch
from tensordict.nn import TensorDictSequential
from tensordict.utils import NestedKey

from elsllm_rl.modules.hopfield import HopfieldRetrieval
from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection
from elsllm_rl.modules.lm.language_model import FrozenLanguageModel

__all__ = ["make_kebse"]


def make_kebse(
    token_dim: int,
    lm: str | os.PathLike | FrozenLanguageModel = "minilm",
    beta: float = 1.0,
    *,
    window: int | None = None,
    keep: int | None = None,
    layer: int = -1,
    jlp_scale: str = "paper",
    similarity: str = "dot",
    fold: bool | str = "auto",
    top_k: int | None = None,
    chunk_size: int | None = None,
    retrieval_cache: int = 0,
    seed: int = 0,
    patterns: torch.Tensor | None = None,
    in_key: NestedKey = "token",
    out_key: NestedKey = "belief",
) -> TensorDictSequential:
    """Builds the Knowledge-Enhanced Belief State Estimator of the paper.

    ``token -> JohnsonLindenstraussProjection -> HopfieldRetrieval -> FrozenLanguageModel``.
    Intermediate keys: ``"query"`` (``q = P x``, absent when folded) and ``"lm_input"``
    (the aligned embedding ``e``). The LM step also reads ``"env_index"`` and ``"is_init"``
    when present (see :class:`~elsllm_rl.modules.lm.FrozenLanguageModel`).

    Args:
        token_dim: ``d_a + d_o``.
        lm: ``"minilm"``, ``"tiny"``, ``"tiny-gpt2"``, a model directory, or a built
            :class:`FrozenLanguageModel`.
        beta: Hopfield inverse temperature (``>= 0``, ``inf`` for the arg-max).
        window: LM context bound in tokens (``None``: 128, or the LM's position limit if smaller).
        keep: tokens kept at a window re-encode (default ``window // 4``).
        layer: the LM hidden state used as belief (``-1``: the last).
        jlp_scale: ``"paper"`` (variance ``(d_a+d_o)/d_emb``) or ``"jl"`` (``1/d_emb``).
        similarity: ``"dot"`` (the paper) or ``"cosine"`` (HELM).
        fold: precompute ``E P`` and score tokens directly; ``"auto"`` folds when
            ``token_dim < d_emb``.
        top_k: mix only the ``k`` best vocabulary rows.
        chunk_size: vocabulary chunking of the retrieval (``None``: automatic).
        retrieval_cache: remember this many distinct tokens' retrievals (``0``: off).
        seed: seed of ``P`` (and of the tiny LM's initialisation).
        patterns: the Hopfield patterns ``E`` (``(|V|, d_emb)``); default the LM's own
            input-embedding matrix (a random-weight LM retrieves over the pre-trained one's).
        in_key: the token key.
        out_key: the belief key.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> kebse = make_kebse(20, lm="tiny", beta=2.0, window=16)
        >>> td = kebse(TensorDict({"token": torch.rand(4, 20)}, batch_size=[4]))
        >>> td["belief"].shape
        torch.Size([4, 32])
    """
    if not isinstance(token_dim, int) or token_dim < 1:
        raise ValueError(f"token_dim must be a positive integer, got {token_dim!r}")
    if not isinstance(lm, FrozenLanguageModel):
        lm = FrozenLanguageModel(lm, window=window, keep=keep, layer=layer, seed=seed, out_keys=[out_key])
    jlp = JohnsonLindenstraussProjection(
        token_dim, lm.width, scale=jlp_scale, seed=seed, in_keys=[in_key], out_keys=["query"]
    ).to(lm.device)  # drawn on the CPU (the same P on every device), kept beside the LM
    if fold == "auto":
        fold = token_dim < lm.width
    mhn = HopfieldRetrieval(
        lm.input_embeddings if patterns is None else patterns.to(lm.device),
        beta,
        similarity=similarity,
        projection=jlp if fold else None,
        top_k=top_k,
        chunk_size=chunk_size,
        cache_size=retrieval_cache,
        out_keys=["lm_input"],
    )
    modules = [mhn, lm] if fold else [jlp, mhn, lm]
    return TensorDictSequential(*modules)
