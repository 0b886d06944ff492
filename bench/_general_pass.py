"""The belief step before issue 12, for the benchmarks that price what the one-token kernel bought.

Before issue 12 a step ran the general causal pass for one token (``encode`` with ``T = 1``);
``IncrementalTransformer``'s step now runs its one-token decode path, which computes the
same function (``tests/modules/test_frozen_lm.py`` checks it). This puts the old path back
on one kernel instance.
"""
from __future__ import annotations

from elsllm_rl.modules.lm import IncrementalTransformer


def use_general_pass(kernel: IncrementalTransformer) -> IncrementalTransformer:
    """Makes ``kernel``'s steps run the general causal pass for one token."""
    kernel._decode = lambda e, length, rows: kernel.encode(e[:, None], length, rows)[:, 0]
    return kernel
