"""The one re-encode schedule of an absolute-position LM's bounded context."""
from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["WindowSchedule"]


@dataclass(frozen=True)
class WindowSchedule:
    """A context of at most ``window`` tokens, re-encoded down to its last ``keep`` when full.

    The incremental LM holds ``k + 1`` tokens after adding the token of episode step ``k``
    while ``k < window``; when its cache is full it re-encodes the last ``keep`` tokens at
    positions ``0..keep-1``, so afterwards the count cycles through ``keep + 1 .. window``
    with period ``window - keep``. Positions never exceed ``window - 1`` (valid for absolute
    position embeddings) and a step costs on average ``1 + keep / (window - keep)`` token
    passes however long the episode. The kernel follows this schedule
    (:meth:`is_full`), and the learner's recompute over stored steps reads it back
    (:meth:`context_lengths`).

    Examples:
        >>> WindowSchedule(window=4, keep=2).context_lengths(torch.arange(8)).tolist()
        [1, 2, 3, 4, 3, 4, 3, 4]
    """

    window: int
    keep: int

    def __post_init__(self):
        if self.window < 2:
            raise ValueError(f"window must be >= 2, got {self.window}")
        if not 1 <= self.keep < self.window:
            raise ValueError(f"keep must be in 1..window-1, got {self.keep} (window {self.window})")

    def is_full(self, length: torch.Tensor) -> torch.Tensor:
        """Which contexts of ``length`` tokens must be re-encoded before the next token."""
        return length >= self.window

    def context_lengths(self, steps: torch.Tensor) -> torch.Tensor:
        """Tokens in the context once the token of episode step ``steps`` is added: a
        function of the step alone, so the context of step ``k`` is steps ``k - c + 1 .. k``
        of its episode."""
        steps = steps.long()
        period = self.window - self.keep
        after = self.keep + 1 + torch.remainder(steps - self.window, period)
        return torch.where(steps < self.window, steps + 1, after)
