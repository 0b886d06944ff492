"""DTQN's replay: single steps in a TorchRL storage, sampled as ``[B, T]`` trajectory slices.

TorchRL's :class:`~torchrl.data.SliceSampler` (fragmented mode) rebuilds its table of
trajectory runs from the whole storage after every write, so that with one update per env
step (DTQN's protocol: a write, then a sample, every step) each sample costs time in
proportion to the steps stored: about 0.1 s at 100k steps on 2 cores, as much as the update
itself (``bench/dtqn_replay.py``). :class:`SliceReplay` keeps the same storage and writer and
draws slices from the same distribution (a trajectory uniformly among those in the buffer,
then a start uniformly among the positions where a slice of ``min(length, T)`` steps fits:
kevslinger/DTQN's ``ReplayBuffer.sample`` too), from an index it updates as steps are written
and overwritten, so a sample costs the same whatever the buffer holds.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer

__all__ = ["SliceReplay", "load_replay", "make_slice_buffer", "replay_state", "sample_slices"]

TRAJ_KEY = ("collector", "traj_ids")
STEP_KEY = "episode_step"
MASK_KEY = ("collector", "mask")


class SliceReplay:
    """A replay buffer of single steps sampled as ``[batch_slices, context]`` slices.

    Steps of several envs may interleave in the storage (each step names its trajectory,
    ``("collector", "traj_ids")``, and its step number, ``episode_step``); a slice never
    crosses an episode boundary. Trajectories shorter than ``context`` give short slices,
    padded at the end by repeating their last step, with ``("collector", "mask")`` true on
    the real positions. When the storage is full the oldest steps are overwritten (TorchRL's
    round-robin writer) and leave the index with them.

    Args:
        capacity: steps kept.
        context: ``T``, the slice length.
        batch_slices: ``B``, slices a sample.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> replay = SliceReplay(capacity=100, context=4, batch_slices=3)
        >>> steps = TensorDict({"observation": torch.arange(10.0),
        ...                     "episode_step": torch.tensor([0, 1, 2, 3, 4, 5, 0, 1, 2, 3]),
        ...                     ("collector", "traj_ids"): torch.tensor([0] * 6 + [1] * 4)}, [10])
        >>> _ = replay.extend(steps)
        >>> batch = replay.sample()
        >>> batch.shape, batch["collector", "mask"].all().item()
        (torch.Size([3, 4]), True)
    """

    def __init__(self, capacity: int, context: int, batch_slices: int):
        if capacity < 1 or context < 1 or batch_slices < 1:
            raise ValueError(f"capacity, context and batch_slices must be >= 1, got {capacity}, {context}, "
                             f"{batch_slices}")
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=batch_slices * context)
        self.context, self.batch_slices = context, batch_slices
        self._slot_traj = [-1] * capacity  # the trajectory each storage slot holds a step of (-1: none)
        self._runs: dict[int, list] = {}  # trajectory -> [its slots in step order, index of the first live one]
        self._ids: list[int] = []  # the trajectories in the buffer, for a uniform draw
        self._where: dict[int, int] = {}  # trajectory -> its place in _ids

    @property
    def storage(self) -> LazyTensorStorage:
        return self.buffer.storage

    @property
    def writer(self):
        return self.buffer.writer

    def __len__(self) -> int:
        return len(self.buffer)

    def extend(self, steps: TensorDictBase) -> torch.Tensor:
        """Writes ``steps`` (a flat batch, in step order within each trajectory); returns
        the storage slots written."""
        slots = self.buffer.extend(steps)
        self._index(slots.reshape(-1).tolist(), steps.get(TRAJ_KEY).reshape(-1).tolist())
        return slots

    def _index(self, slots: list[int], trajs: list[int]) -> None:
        for slot, traj in zip(slots, trajs, strict=True):
            old = self._slot_traj[slot]
            if old >= 0:  # overwritten: the oldest live step of its trajectory
                run = self._runs[old]
                if run[0][run[1]] == slot:
                    run[1] += 1
                else:  # not written in step order (a hand-made batch): find it
                    run[0].remove(slot)
                if run[1] >= len(run[0]):
                    self._drop(old)
                elif run[1] > 64 and run[1] * 2 > len(run[0]):
                    del run[0][: run[1]]
                    run[1] = 0
            self._slot_traj[slot] = traj
            run = self._runs.get(traj)
            if run is None:
                self._runs[traj] = [[slot], 0]
                self._where[traj] = len(self._ids)
                self._ids.append(traj)
            else:
                run[0].append(slot)

    def _drop(self, traj: int) -> None:
        del self._runs[traj]
        i = self._where.pop(traj)
        last = self._ids.pop()
        if last != traj:
            self._ids[i] = last
            self._where[last] = i

    def reindex(self) -> None:
        """Rebuilds the index from the storage (each trajectory's slots sorted by step number)."""
        n = len(self)
        self._slot_traj = [-1] * len(self._slot_traj)
        self._runs, self._ids, self._where = {}, [], {}
        if not n:
            return
        stored = self.storage[:n]
        traj, step = stored.get(TRAJ_KEY).reshape(-1), stored.get(STEP_KEY).reshape(-1)
        order = torch.argsort(traj * (int(step.max()) + 1) + step, stable=True)
        self._index(order.tolist(), traj[order].tolist())

    def sample(self) -> TensorDictBase:
        """A ``[batch_slices, context]`` batch of slices with ``("collector", "mask")`` set."""
        if not self._ids:
            raise RuntimeError("the replay buffer is empty: nothing to sample")
        b, t = self.batch_slices, self.context
        picks = torch.randint(len(self._ids), (b,)).tolist()
        where = torch.rand(b).tolist()
        slots, mask = [], torch.zeros(b, t, dtype=torch.bool)
        for i, (pick, u) in enumerate(zip(picks, where, strict=True)):
            run, head = self._runs[self._ids[pick]]
            length = len(run) - head
            n = min(length, t)
            start = head + int(u * (length - n + 1))
            piece = run[start:start + n]
            slots.extend(piece + [piece[-1]] * (t - n))
            mask[i, :n] = True
        batch = self.storage[torch.tensor(slots)].reshape(b, t)
        batch.set(MASK_KEY, mask)
        return batch


def make_slice_buffer(capacity: int, context: int, batch_slices: int) -> SliceReplay:
    """DTQN's replay buffer (:class:`SliceReplay`)."""
    return SliceReplay(capacity, context, batch_slices)


def sample_slices(replay: SliceReplay) -> TensorDictBase:
    """A ``[B, T]`` batch of slices with ``("collector", "mask")`` set."""
    return replay.sample()


def replay_state(replay: SliceReplay) -> dict:
    """What a checkpoint keeps of the replay buffer: its filled steps, the write position, and
    the next free trajectory id (a resumed collector numbers its trajectories from 0 again).

    About 320 bytes a step on MiniGrid's symbolic view (100 MB at 300k steps)."""
    n = len(replay)
    data = replay.storage[:n].clone() if n else None  # a copy: a saved view would save the whole capacity
    next_id = int(data.get(TRAJ_KEY).max()) + 1 if n else 0
    return {"data": data, "writer": replay.writer.state_dict(), "next_traj_id": next_id}


def load_replay(replay: SliceReplay, state: dict) -> int:
    """Refills an empty ``replay`` from :func:`replay_state`: the same steps at the same storage
    positions and write cursor. Returns the offset to add to the resumed run's trajectory ids."""
    if state["data"] is not None:
        replay.buffer.extend(state["data"])
        replay.writer.load_state_dict(state["writer"])
        replay.reindex()
    return state["next_traj_id"]
