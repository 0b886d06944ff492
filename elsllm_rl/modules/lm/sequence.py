"""The belief over stored trajectory slices: what the incremental LM computed, recomputed in
one batched causal pass per context segment (with gradients, for trainable memories)."""
from __future__ import annotations

from collections.abc import Callable

import torch

from elsllm_rl.modules.lm.window import WindowSchedule

__all__ = ["recompute_over_slices"]


def recompute_over_slices(
    lm_pass: Callable[[torch.Tensor], torch.Tensor],
    embeddings: torch.Tensor,
    steps: torch.Tensor,
    schedule: WindowSchedule,
    prefix_embeddings: torch.Tensor | None = None,
) -> torch.Tensor:
    """Beliefs of ``(N, T)`` stored steps, equal to what the incremental LM gave them.

    Every step's context (:meth:`WindowSchedule.context_lengths`) is a run of the steps before it in
    the same episode; steps whose contexts start at the same token share one causal pass
    (a "segment": from an episode start or a window re-encode to the next), so the work
    is about one LM pass over the tokens plus ``keep`` tokens per re-encode.

    Args:
        lm_pass: a causal pass ``(S, L, d) -> (S, L, d)`` at positions ``0..L-1`` (e.g.
            :meth:`FrozenLanguageModel.sequence`, with gradients when the inputs have them).
            Right padding is harmless: it only follows the real tokens.
        embeddings: ``(N, T, d)`` aligned inputs of the stored steps, in time order per env.
        steps: ``(N, T)`` episode step of each (``0`` at an episode start), e.g. the
            ``episode_length`` entry at the root of the stored steps.
        schedule: the LM's window and re-encode schedule (its kernel's).
        prefix_embeddings: ``(N, P, d)`` the inputs of the ``P`` steps before the slices
            (the previous batch's last steps), for contexts that begin before them.

    Returns:
        ``(N, T, d)`` beliefs.

    Raises:
        ValueError: a context reaches back before the prefix.
    """
    n, t, _ = embeddings.shape
    p = 0 if prefix_embeddings is None else prefix_embeddings.shape[1]
    full = embeddings if p == 0 else torch.cat([prefix_embeddings, embeddings], 1)
    c = schedule.context_lengths(steps)  # (N, T)
    dev = embeddings.device
    steps = steps.to(dev)
    times = torch.arange(t, device=dev)[None, :] + p  # time index of each step in `full`
    start = times - (c - 1)  # time index where each step's context begins
    if bool((start < 0).any()):
        raise ValueError(
            f"a context reaches {int(-start.min())} steps before the slices; pass at least "
            f"{schedule.window - 1} preceding steps as prefix_embeddings"
        )
    # A new segment begins where the context start moves (episode start or re-encode).
    new_segment = torch.ones(n, t, dtype=torch.bool, device=dev)
    new_segment[:, 1:] = start[:, 1:] != start[:, :-1]
    seg_env, seg_col = new_segment.nonzero(as_tuple=True)
    seg_start = start[seg_env, seg_col]
    seg_id = torch.cumsum(new_segment.reshape(-1), 0).reshape(n, t) - 1  # segment of each step
    seg_end = torch.full((len(seg_env),), -1, dtype=torch.long, device=dev).scatter_reduce(
        0, seg_id.reshape(-1), times.expand(n, t).reshape(-1), reduce="amax"
    )
    length = seg_end - seg_start + 1
    width = int(length.max())
    offsets = torch.arange(width, device=dev)[None, :]
    index = (seg_start[:, None] + offsets).clamp(max=p + t - 1)  # (S, L) time indices
    batch = full[seg_env[:, None], index]
    batch = batch * (offsets < length[:, None]).unsqueeze(-1).to(batch.dtype)
    hidden = lm_pass(batch)  # (S, L, d)
    pos_in_segment = times - start  # (N, T)
    return hidden[seg_id, pos_in_segment]
