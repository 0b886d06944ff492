from __future__ import annotations

from collections import Counter

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from elsllm_rl.training.slice_replay import SliceReplay, load_replay, replay_state


def _episodes(lengths, first_traj=0, interleave=False):
    """Steps of episodes of the given lengths; ``interleave``: two at a time, alternating."""
    rows = []
    for k, n in enumerate(lengths):
        rows += [(first_traj + k, s) for s in range(n)]
    if interleave:
        rows.sort(key=lambda r: (r[0] // 2, r[1], r[0]))
    traj = torch.tensor([r[0] for r in rows])
    step = torch.tensor([r[1] for r in rows])
    return TensorDict({"observation": (traj * 1000 + step).float(), "episode_step": step,
                       ("collector", "traj_ids"): traj}, [len(rows)])


def _check_slices(batch, t):
    mask = batch["collector", "mask"]
    traj, step, obs = batch["collector", "traj_ids"], batch["episode_step"], batch["observation"]
    for b in range(batch.shape[0]):
        n = int(mask[b].sum())
        assert n >= 1 and mask[b, :n].all() and not mask[b, n:].any()
        assert (traj[b, :n] == traj[b, 0]).all() and (step[b, 1:n] - step[b, :n - 1] == 1).all()
        assert torch.equal(obs[b, :n], traj[b, :n] * 1000.0 + step[b, :n])  # the stored step itself
        assert (traj[b, n:] == traj[b, n - 1]).all() and (step[b, n:] == step[b, n - 1]).all()  # padding


def test_slices_are_consecutive_steps_of_one_episode_padded_at_the_end():
    torch.manual_seed(0)
    replay = SliceReplay(capacity=1000, context=6, batch_slices=64)
    replay.extend(_episodes([3, 10, 6, 1, 8], interleave=True))
    batch = replay.sample()
    assert batch.shape == (64, 6)
    _check_slices(batch, 6)
    assert (batch["collector", "mask"].sum(-1) < 6).any()


def test_it_draws_the_slices_torchrl_s_slice_sampler_draws():
    """The same distribution over (trajectory, first step) as TorchRL's SliceSampler
    (strict_length=False), which it replaces: a trajectory uniformly, then a start where a
    slice of min(length, T) steps fits."""
    lengths, t, draws = [2, 5, 9, 14], 6, 40_000
    data = _episodes(lengths, interleave=True)
    torchrl = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=t * 400, sampler=SliceSampler(
        slice_len=t, traj_key=("collector", "traj_ids"), step_key="episode_step", fragmented=True,
        strict_length=False, output_layout="batch_time"))
    torchrl.extend(data)
    ours = SliceReplay(capacity=100, context=t, batch_slices=400)
    ours.extend(data)
    torch.manual_seed(0)
    counts = {"torchrl": Counter(), "ours": Counter()}
    for _ in range(draws // 400):
        for name, batch in (("torchrl", torchrl.sample()), ("ours", ours.sample())):
            counts[name].update(zip(batch["collector", "traj_ids"][:, 0].tolist(),
                                    batch["episode_step"][:, 0].tolist()))
    expected = {(k, s): 1 / len(lengths) / (n - min(n, t) + 1)
                for k, n in enumerate(lengths) for s in range(n - min(n, t) + 1)}
    for name, counter in counts.items():
        assert set(counter) == set(expected), name
        for key, p in expected.items():
            assert abs(counter[key] / draws - p) < 0.01, (name, key, counter[key] / draws, p)


def test_overwritten_steps_leave_the_index():
    """At capacity the oldest steps are overwritten; a slice never holds one, and an episode
    overwritten whole is never drawn again."""
    torch.manual_seed(0)
    replay = SliceReplay(capacity=20, context=4, batch_slices=200)
    replay.extend(_episodes([7, 7]))  # slots 0-13
    replay.extend(_episodes([9, 5], first_traj=2))  # slots 14-19, then 0-7: episode 0 and one step of 1 gone
    batch = replay.sample()
    _check_slices(batch, 4)
    traj, step = batch["collector", "traj_ids"], batch["episode_step"]
    assert 0 not in traj.tolist()
    assert step[traj == 1].min() == 1
    assert set(traj[:, 0].tolist()) == {1, 2, 3}
    assert len(replay) == 20


def test_a_reloaded_buffer_samples_as_the_one_it_was_saved_from():
    replay = SliceReplay(capacity=30, context=5, batch_slices=16)
    replay.extend(_episodes([12, 4, 9], interleave=True))
    replay.extend(_episodes([11], first_traj=3))  # wraps: the oldest steps overwritten
    state = replay_state(replay)
    again = SliceReplay(capacity=30, context=5, batch_slices=16)
    assert load_replay(again, state) == 4
    torch.manual_seed(3)
    a = replay.sample()
    torch.manual_seed(3)
    b = again.sample()
    _check_slices(b, 5)
    assert sorted(replay._ids) == sorted(again._ids)
    assert {k: v[0][v[1]:] for k, v in replay._runs.items()} == {k: v[0][v[1]:] for k, v in again._runs.items()}
    if replay._ids == again._ids:  # the same draw order: the same batch
        assert (a == b).all()
    # and both go on overwriting the same steps
    more = _episodes([6], first_traj=4)
    replay.extend(more)
    again.extend(more)
    assert {k: v[0][v[1]:] for k, v in replay._runs.items()} == {k: v[0][v[1]:] for k, v in again._runs.items()}


def test_an_empty_buffer_says_so():
    with pytest.raises(RuntimeError, match="empty"):
        SliceReplay(capacity=10, context=3, batch_slices=2).sample()
