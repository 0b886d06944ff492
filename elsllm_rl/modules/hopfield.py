"""Modern-Hopfield retrieval over the LM's vocabulary (the MHN of ELSLLM)."""
from __future__ import annotations

import hashlib
import math
from collections import OrderedDict

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from elsllm_rl.modules.jlp import JohnsonLindenstraussProjection

__all__ = ["HopfieldRetrieval"]

_SIMILARITIES = ("dot", "cosine")
# Score matrices larger than this many elements are processed in vocabulary chunks.
_AUTO_CHUNK_ELEMENTS = 1 << 22


def _check_beta(beta: float) -> float:
    beta = float(beta)
    if math.isnan(beta):
        raise ValueError("Hopfield beta must be a number >= 0, got NaN")
    if beta < 0:
        raise ValueError(f"Hopfield beta must be >= 0 (0: vocabulary mean, inf: arg-max row), got {beta}")
    return beta


class HopfieldRetrieval(TensorDictModuleBase):
    """``e = softmax(beta * sim(E, q))^T E``: retrieval of a word-embedding mix.

    ``E`` is the LM's whole input-embedding matrix ``(|V|, d_emb)`` (a frozen buffer).
    ``beta = 0`` returns the vocabulary mean, ``beta = inf`` exactly the arg-max row, a
    finite ``beta`` the soft mix. The similarity is the paper's dot product ``E q``
    (default) or HELM's cosine ``E q / (|E_i| |q|)``.

    Folding: given the ``projection`` (the JLP ``P``), the module reads the token ``x``
    instead of the query and scores with the precomputed keys ``E P`` (``(|V|, d_in)``),
    which is cheaper when ``d_in < d_emb``; the result equals the unfolded path within
    float tolerance. Memory stays bounded for large vocabularies: score matrices are
    processed in vocabulary chunks with a streaming softmax (``chunk_size``; ``None`` picks
    chunks when the score matrix would exceed 4M elements). ``top_k`` restricts the mix to
    the ``k`` best-scoring rows.

    Args:
        embeddings: ``(|V|, d_emb)`` word embeddings.
        beta: inverse temperature, ``>= 0`` (``float("inf")`` for the arg-max).
        similarity: ``"dot"`` or ``"cosine"``.
        projection: fold this JLP into the keys (reads the token, not the query).
        top_k: keep only the ``k`` best rows (``None``: the whole vocabulary).
        chunk_size: vocabulary rows per chunk (``None``: automatic, ``0``: never chunk).
        cache_size: remember the retrieval of up to this many distinct inputs (LRU, keyed
            by a 128-bit BLAKE2 digest of the input's bytes). The retrieval is a deterministic function of its input,
            so a hit returns what the computation would (within float rounding of a
            different batch); grid worlds repeat tokens often. ``0`` (default) disables it.
        in_keys: defaults to ``["query"]``, or ``projection.in_keys`` when folded.
        out_keys: defaults to ``["lm_input"]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> E = torch.randn(100, 16)
        >>> mhn = HopfieldRetrieval(E, beta=float("inf"), similarity="cosine")
        >>> out = mhn(TensorDict({"query": 3 * E[7:8]}, batch_size=[1]))
        >>> torch.equal(out["lm_input"], E[7:8])
        True
    """

    def __init__(
        self,
        embeddings: torch.Tensor,
        beta: float = 1.0,
        *,
        similarity: str = "dot",
        projection: JohnsonLindenstraussProjection | None = None,
        top_k: int | None = None,
        chunk_size: int | None = None,
        cache_size: int = 0,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ):
        super().__init__()
        if cache_size < 0:
            raise ValueError(f"cache_size must be >= 0, got {cache_size}")
        self.cache_size = int(cache_size)
        self._cache: OrderedDict[bytes, torch.Tensor] = OrderedDict()
        self.cache_hits = 0
        self.cache_lookups = 0
        if embeddings.ndim != 2:
            raise ValueError(f"Hopfield embeddings must be (|V|, d_emb), got shape {tuple(embeddings.shape)}")
        if similarity not in _SIMILARITIES:
            raise ValueError(f"Hopfield similarity must be one of {_SIMILARITIES}, got {similarity!r}")
        if top_k is not None and not 1 <= top_k <= embeddings.shape[0]:
            raise ValueError(f"top_k must be in 1..|V|={embeddings.shape[0]}, got {top_k}")
        if chunk_size is not None and chunk_size < 0:
            raise ValueError(f"chunk_size must be >= 0, got {chunk_size}")
        self.beta = _check_beta(beta)
        self.similarity = similarity
        self.top_k = top_k
        self.chunk_size = chunk_size
        embeddings = embeddings.detach().to(torch.float32)
        self.register_buffer("embeddings", embeddings, persistent=False)
        norms = embeddings.norm(dim=-1).clamp_min(1e-8)
        self.register_buffer("_inv_norms", 1.0 / norms, persistent=False)
        self.projection = projection
        if projection is not None:
            if projection.out_features != embeddings.shape[1]:
                raise ValueError(
                    f"the projection maps to {projection.out_features} dims but the LM embeddings have "
                    f"{embeddings.shape[1]}"
                )
            keys = embeddings * self._inv_norms[:, None] if similarity == "cosine" else embeddings
            self.register_buffer("_folded_keys", keys @ projection.weight, persistent=False)
        default_in = list(projection.in_keys) if projection is not None else ["query"]
        self.in_keys = default_in if in_keys is None else list(in_keys)
        self.out_keys = ["lm_input"] if out_keys is None else list(out_keys)

    @property
    def embedding_dim(self) -> int:
        return self.embeddings.shape[1]

    @property
    def folded(self) -> bool:
        return self.projection is not None

    # ------------------------------------------------------------------ scores
    def _scores(self, x: torch.Tensor, rows: slice) -> torch.Tensor:
        """Similarity (before beta) of each input with vocabulary rows ``rows``."""
        if self.folded:
            s = x @ self._folded_keys[rows].T
            if self.similarity == "cosine":
                s = s / self.projection.project(x).norm(dim=-1, keepdim=True).clamp_min(1e-8)
            return s
        s = x @ self.embeddings[rows].T
        if self.similarity == "cosine":
            s = s * self._inv_norms[rows] / x.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        return s

    def _chunk(self, n: int) -> int:
        vocab = self.embeddings.shape[0]
        if self.chunk_size == 0:
            return vocab
        if self.chunk_size is not None:
            return self.chunk_size
        if n * vocab <= _AUTO_CHUNK_ELEMENTS:
            return vocab
        return max(1024, _AUTO_CHUNK_ELEMENTS // max(n, 1))

    def retrieve(self, x: torch.Tensor) -> torch.Tensor:
        """Retrieves ``e`` for inputs ``x`` (tokens when folded, else queries), shape ``(..., d)``."""
        if self.cache_size == 0 or x.requires_grad:
            return self._retrieve(x)
        lead = x.shape[:-1]
        flat = x.detach().reshape(-1, x.shape[-1]).to(torch.float32).contiguous()
        raw = flat.cpu().numpy()
        keys = [hashlib.blake2b(row.tobytes(), digest_size=16).digest() for row in raw]
        out = torch.empty(flat.shape[0], self.embedding_dim, device=flat.device)
        missing = []
        for i, key in enumerate(keys):
            hit = self._cache.get(key)
            if hit is None:
                missing.append(i)
            else:
                self._cache.move_to_end(key)
                out[i] = hit
        self.cache_lookups += len(keys)
        self.cache_hits += len(keys) - len(missing)
        if missing:
            idx = torch.tensor(missing, device=flat.device)
            fresh = self._retrieve(flat[idx])
            out[idx] = fresh
            for j, i in enumerate(missing):
                self._cache[keys[i]] = fresh[j].clone()
            while len(self._cache) > self.cache_size:
                self._cache.popitem(last=False)
        return out.reshape(*lead, self.embedding_dim)

    @property
    def cache_hit_rate(self) -> float:
        return self.cache_hits / max(self.cache_lookups, 1)

    def _retrieve(self, x: torch.Tensor) -> torch.Tensor:
        expected = self.projection.in_features if self.folded else self.embedding_dim
        if x.shape[-1] != expected:
            what = "token (d_a + d_o)" if self.folded else "query (d_emb)"
            raise ValueError(f"Hopfield retrieval expects a {what} of size {expected}, got last dim {x.shape[-1]}")
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1]).to(torch.float32)
        n, vocab = x.shape[0], self.embeddings.shape[0]
        if self.beta == 0.0:
            out = self.embeddings.mean(0).expand(n, -1).clone()
        elif self.top_k is not None or math.isinf(self.beta):
            out = self._retrieve_top(x, 1 if math.isinf(self.beta) else self.top_k)
        else:
            chunk = self._chunk(n)
            if chunk >= vocab:
                p = torch.softmax(self.beta * self._scores(x, slice(None)), dim=-1)
                out = p @ self.embeddings
            else:
                out = self._retrieve_streaming(x, chunk)
        return out.reshape(*lead, self.embedding_dim)

    def _retrieve_streaming(self, x: torch.Tensor, chunk: int) -> torch.Tensor:
        """Softmax mix over vocabulary chunks with a running max (exact, bounded memory)."""
        n = x.shape[0]
        m = torch.full((n, 1), -math.inf, device=x.device)
        total = torch.zeros(n, 1, device=x.device)
        acc = torch.zeros(n, self.embedding_dim, device=x.device)
        for start in range(0, self.embeddings.shape[0], chunk):
            rows = slice(start, start + chunk)
            s = self.beta * self._scores(x, rows)
            m_new = torch.maximum(m, s.max(dim=-1, keepdim=True).values)
            correction = torch.exp(m - m_new)
            p = torch.exp(s - m_new)
            total = total * correction + p.sum(-1, keepdim=True)
            acc = acc * correction + p @ self.embeddings[rows]
            m = m_new
        return acc / total

    def _retrieve_top(self, x: torch.Tensor, k: int) -> torch.Tensor:
        """Softmax over the ``k`` best rows (``k = 1`` is the arg-max row)."""
        n, vocab = x.shape[0], self.embeddings.shape[0]
        chunk = self._chunk(n)
        best_vals = best_idx = None
        for start in range(0, vocab, chunk):
            s = self._scores(x, slice(start, start + chunk))
            vals, idx = s.topk(min(k, s.shape[-1]), dim=-1)
            idx = idx + start
            if best_vals is not None:
                vals = torch.cat([best_vals, vals], -1)
                idx = torch.cat([best_idx, idx], -1)
                vals, pos = vals.topk(k, dim=-1)
                idx = idx.gather(-1, pos)
            best_vals, best_idx = vals, idx
        rows = self.embeddings[best_idx]  # (n, k, d)
        if k == 1:
            return rows[:, 0]
        w = torch.softmax(self.beta * best_vals, dim=-1)
        return (w.unsqueeze(-1) * rows).sum(1)

    def _apply(self, fn, recurse: bool = True):
        super()._apply(fn, recurse)
        self._cache.clear()  # its rows live where the embeddings were
        return self

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.retrieve(tensordict.get(self.in_keys[0])))
        return tensordict

    def extra_repr(self) -> str:
        return (
            f"vocab={self.embeddings.shape[0]}, d_emb={self.embedding_dim}, beta={self.beta}, "
            f"similarity={self.similarity!r}, folded={self.folded}, top_k={self.top_k}"
        )
