from __future__ import annotations

import pytest
import torch

from elsllm_rl import BeliefTransform, make_env
from elsllm_rl.modules.lm.sequence import recompute_over_slices
from elsllm_rl.modules.lm.window import WindowSchedule
from tests.transforms.test_belief import _aligned

W, KEEP = 8, 3
SCHEDULE = WindowSchedule(W, KEEP)


def test_context_lengths_follow_the_incremental_kernel():
    from elsllm_rl.modules import FrozenLanguageModel

    lm = FrozenLanguageModel("tiny", window=W, keep=KEEP)
    lm.allocate(1)
    for k in range(40):
        lm.kernel.step(torch.zeros(1, lm.width))
        assert int(lm.kernel.length[0]) == int(lm.schedule.context_lengths(torch.tensor(k)))
    assert lm.schedule == SCHEDULE


def _collect(steps=60):
    env = make_env("RandomMaze", num_envs=3, seed=0, illegal_move="stay", max_steps=13)
    env.append_transform(BeliefTransform(lm="tiny", beta=2.0, window=W, keep=KEEP))
    data = env.rollout(steps, break_when_any_done=False)
    ref = BeliefTransform(lm="tiny", beta=2.0, window=W, keep=KEEP, token_dim=data["token"].shape[-1])
    e = torch.stack([_aligned(ref, data["token"][i]) for i in range(3)])
    return data, ref, e


def test_learner_recompute_equals_collection_with_and_without_prefix():
    data, ref, e = _collect()
    steps = data["episode_length"][..., 0]
    assert (steps >= W).any(), "needs re-encodes"
    first = recompute_over_slices(ref.lm.sequence, e[:, :30], steps[:, :30], SCHEDULE)
    torch.testing.assert_close(first, data["belief"][:, :30], atol=1e-4, rtol=0)
    # the second batch: its first contexts begin in the first batch
    second = recompute_over_slices(
        ref.lm.sequence, e[:, 30:], steps[:, 30:], SCHEDULE, prefix_embeddings=e[:, 30 - (W - 1) : 30]
    )
    torch.testing.assert_close(second, data["belief"][:, 30:], atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="prefix"):
        recompute_over_slices(ref.lm.sequence, e[:, 30:], steps[:, 30:], SCHEDULE)


def test_gradients_reach_the_inputs_and_not_the_frozen_lm():
    data, ref, e = _collect(20)
    e = e.clone().requires_grad_(True)
    out = recompute_over_slices(ref.lm.sequence, e, data["episode_length"][..., 0], SCHEDULE)
    out.sum().backward()
    assert e.grad is not None and e.grad.abs().sum() > 0
    assert all(p.grad is None for p in ref.lm.hf_model.parameters())
