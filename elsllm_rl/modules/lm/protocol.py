"""What an incremental LM kernel is: the one protocol the LM module drives, whatever the model family."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from elsllm_rl.modules.lm.caches import KVCache, StartCache

__all__ = ["IncrementalLM"]


@runtime_checkable
class IncrementalLM(Protocol):
    """One token per env per call through a frozen stack, with per-env state.

    Implemented by :class:`~elsllm_rl.modules.lm.transformer.IncrementalTransformer`
    (BERT, RoBERTa, GPT-2: a bounded window, re-encoded when full) and
    :class:`~elsllm_rl.modules.lm.transfo_xl_kernel.IncrementalTransfoXL` (a sliding
    segment memory). Both keep their state in a :class:`KVCache` and their episode-start
    passes in a :class:`StartCache`.
    """

    width: int
    window: int
    layer: int
    cache: KVCache
    start_cache: StartCache

    @property
    def batch_size(self) -> int: ...

    @property
    def length(self) -> torch.Tensor: ...

    @property
    def device(self) -> torch.device: ...

    def allocate(self, batch_size: int) -> None:
        """(Re)allocates empty state for ``batch_size`` envs."""

    def reset(self, mask: torch.Tensor) -> None:
        """Empties the state of the envs where ``mask`` is ``True``."""

    def step(self, e: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Appends one embedded token per env (``rows``: which envs) and returns their beliefs."""

    def refresh(self, weights) -> None:
        """Reads new weights (trained, or moved to another device)."""

    def tensors(self) -> dict[str, torch.Tensor]:
        """Every tensor the kernel computes with."""
