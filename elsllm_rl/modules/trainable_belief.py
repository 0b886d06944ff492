"""A belief with a trainable part (the ELSLLM-TrainInput and -TrainLLM ablations)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from elsllm_rl.modules.lm.language_model import LanguageModel
from elsllm_rl.modules.lm.sequence import recompute_over_slices

__all__ = ["TrainableBelief"]


class TrainableBelief(TensorDictModuleBase):
    """``token -> input_map -> LM -> belief`` where ``input_map`` or the LM trains.

    At collection (inside the policy) it runs the LM incrementally, one token per env per
    step, resetting an env's context where ``is_init`` is set, exactly as
    :class:`~elsllm_rl.transforms.BeliefTransform` does. In the learner,
    :meth:`sequence_belief` recomputes the beliefs of stored ``(N, T)`` slices from their
    tokens with gradients (:func:`~elsllm_rl.modules.lm.sequence.recompute_over_slices`),
    with the preceding tokens as context; for the same weights both give the same beliefs.

    Args:
        input_map: token ``(.., d_in)`` -> LM input ``(.., d_emb)`` (a trainable MLP for
            TrainInput; the frozen JLP for TrainLLM).
        lm: the LM (frozen and pre-trained for TrainInput; random and trainable for TrainLLM).
    """

    def __init__(self, input_map: nn.Module, lm: LanguageModel):
        super().__init__()
        self.input_map = input_map
        self.lm = lm
        self.in_keys = ["token", "is_init"]
        self.out_keys = ["belief"]

    @property
    def window(self) -> int:
        return self.lm.window

    def trainable_state_dict(self) -> dict:
        """The trained parameters only (a frozen pre-trained LM is not saved)."""
        trained = {name for name, p in self.named_parameters() if p.requires_grad}
        return {k: v for k, v in self.state_dict().items() if k in trained}

    def refresh(self) -> None:
        """After an update: the incremental kernel re-reads a trained LM's weights."""
        if any(p.requires_grad for p in self.lm.hf_model.parameters()):
            self.lm.refresh()

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        token = tensordict.get("token")
        lead = token.shape[:-1]
        e = self.input_map(token.reshape(-1, token.shape[-1]))
        n = e.shape[0]
        if self.lm.kernel.batch_size != n:
            self.lm.allocate(n)
        is_init = tensordict.get("is_init", None)
        if is_init is not None:
            self.lm.reset(is_init.reshape(-1).bool())
        h = self.lm.kernel.step(e)
        tensordict.set("belief", h.reshape(*lead, -1))
        return tensordict

    def sequence_belief(self, tokens: torch.Tensor, steps: torch.Tensor, prefix: torch.Tensor | None) -> torch.Tensor:
        """Beliefs of ``(N, T)`` stored steps with gradients; ``prefix``: the tokens of the
        steps before them ``(N, P, d_in)`` (``None`` when the slices begin the run)."""
        if prefix is not None and prefix.shape[1] == 0:
            prefix = None
        seq = tokens if prefix is None else torch.cat([prefix, tokens], 1)
        e = self.input_map(seq)
        p = 0 if prefix is None else prefix.shape[1]
        return recompute_over_slices(
            self.lm.sequence, e[:, p:], steps, self.lm.schedule,
            prefix_embeddings=None if p == 0 else e[:, :p],
        )
