"""The per-env state of an incremental LM: its key/value cache, and the cache of episode-start passes."""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import torch

__all__ = ["DEFAULT_START_CACHE", "KVCache", "StartCache"]

#: episode-start passes remembered unless told otherwise (every LM, the belief transform and
#: train.yaml's ``belief_start_cache`` take this): a grid world's first views fit many times over
DEFAULT_START_CACHE = 1024


class KVCache:
    """Every layer's keys and values of each env's tokens, and each env's token count.

    ``keys[l]`` and ``values[l]`` are ``(envs, heads, slots, head_dim)``; ``length[i]`` is
    the number of tokens env ``i`` has added since its reset (its next slot, or the count
    a ring of slots wraps around).

    Args:
        layers: layers that cache keys and values.
        heads: attention heads.
        slots: token slots per env.
        head_dim: width of a head.
        device: where the tensors live.

    Examples:
        >>> cache = KVCache(layers=2, heads=4, slots=8, head_dim=16, device=torch.device("cpu"))
        >>> cache.allocate(3)
        >>> cache.keys[0].shape, cache.length.tolist()
        (torch.Size([3, 4, 8, 16]), [0, 0, 0])
    """

    def __init__(self, layers: int, heads: int, slots: int, head_dim: int, device: torch.device):
        self.layers, self.heads, self.slots, self.head_dim = layers, heads, slots, head_dim
        self.device = device
        self.batch_size = 0
        self.length = torch.zeros(0, dtype=torch.long, device=device)
        self.keys: list[torch.Tensor] = []
        self.values: list[torch.Tensor] = []

    def allocate(self, batch_size: int) -> None:
        """(Re)allocates empty caches for ``batch_size`` envs."""
        shape = (batch_size, self.heads, self.slots, self.head_dim)
        self.keys = [torch.zeros(shape, device=self.device) for _ in range(self.layers)]
        self.values = [torch.zeros(shape, device=self.device) for _ in range(self.layers)]
        self.length = torch.zeros(batch_size, dtype=torch.long, device=self.device)
        self.batch_size = batch_size

    def reset(self, mask: torch.Tensor) -> None:
        """Empties the envs where ``mask`` (shape ``(envs,)``) is ``True``."""
        self.length = torch.where(mask.reshape(-1).to(self.device), 0, self.length)

    def step_inputs(self, e: torch.Tensor, rows: torch.Tensor | None, width: int):
        """A step's inputs checked and moved here: ``(e, rows, env_rows)``, ``env_rows``
        being every env in order when ``rows`` is ``None``.

        Raises:
            ValueError: embeddings of another width, or a token count that is not the
                batch's without ``rows``.
        """
        if e.shape[-1] != width:
            raise ValueError(f"the LM expects embeddings of width {width}, got {e.shape[-1]}")
        if rows is None and e.shape[0] != self.batch_size:
            raise ValueError(f"{e.shape[0]} tokens for {self.batch_size} envs; pass rows for a subset")
        e = e.to(self.device)
        if rows is not None:
            rows = rows.to(self.device)
        env_rows = torch.arange(self.batch_size, device=self.device) if rows is None else rows
        return e, rows, env_rows

    def advance(self, env_rows: torch.Tensor) -> None:
        """One more token for each env of ``env_rows``."""
        self.length = self.length.index_add(0, env_rows, torch.ones_like(env_rows))

    def to(self, device: torch.device) -> None:
        """Moves the caches to ``device``."""
        if device == self.device:
            return
        self.device = device
        self.length = self.length.to(device)
        self.keys = [k.to(device) for k in self.keys]
        self.values = [v.to(device) for v in self.values]

    def first_slot(self, env_rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values at slot 0 of ``env_rows``, ``(layers, envs, heads, head_dim)`` each."""
        k = torch.stack([self.keys[li][env_rows, :, 0] for li in range(self.layers)])
        v = torch.stack([self.values[li][env_rows, :, 0] for li in range(self.layers)])
        return k, v

    def set_first_slot(self, env_rows: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> None:
        """Writes :meth:`first_slot`'s layout back at slot 0 of ``env_rows``."""
        for li in range(self.layers):
            self.keys[li][env_rows, :, 0] = k[li]
            self.values[li][env_rows, :, 0] = v[li]

    def tensors(self) -> dict[str, torch.Tensor]:
        out = {"length": self.length}
        for i, (k, v) in enumerate(zip(self.keys, self.values, strict=True)):
            out[f"keys{i}"], out[f"values{i}"] = k, v
        return out


#: ``(embeddings (N, d), slots (N,), rows or None) -> beliefs (N, d)``: one token per env through the LM
StepPass = Callable[[torch.Tensor, torch.Tensor, "torch.Tensor | None"], torch.Tensor]


class StartCache:
    """The first-token passes of up to ``size`` distinct episode-start embeddings (LRU).

    Remembers, for a first token, its belief and every layer's key and value at slot 0. A
    step whose tokens all start episodes (the resets, which batched envs and collectors
    send on their own) runs the LM only for the tokens not seen before and skips it when
    all hit: a grid world repeats its first views (DoorKey-5x5: 36 distinct ones in 2,000
    resets), and without the cache each reset costs a pass over all the weights. A hit
    returns what was computed in another batch, equal within float rounding.

    Args:
        size: entries kept (``0``: off).
    """

    def __init__(self, size: int = DEFAULT_START_CACHE):
        if size < 0:
            raise ValueError(f"start_cache must be >= 0, got {size}")
        self.size = int(size)
        self.entries: OrderedDict[bytes, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = OrderedDict()
        self.hits = 0

    def __len__(self) -> int:
        return len(self.entries)

    def clear(self) -> None:
        """Forgets every pass (they were computed with other weights)."""
        self.entries.clear()

    def step(self, e: torch.Tensor, length: torch.Tensor, env_rows: torch.Tensor, rows: torch.Tensor | None,
             cache: KVCache, run: StepPass) -> torch.Tensor:
        """One token per env through ``run``, looked up here where every token starts an episode.

        Args:
            e: ``(N, d)`` embeddings. length: ``(N,)`` each env's slot for it.
            env_rows: the envs' rows in ``cache``. rows: as given to the step (``None``: all).
            cache: the kernel's key/value cache (slot 0 is read and written here).
            run: the kernel's pass for the tokens that miss.
        """
        if not (self.size > 0 and not bool(length.any())):
            return run(e, length, rows)
        host = e.cpu().numpy()
        keys = [host[i].tobytes() for i in range(e.shape[0])]
        cached = [self.entries.get(k) for k in keys]
        hit = torch.tensor([c is not None for c in cached], dtype=torch.bool, device=e.device)
        h = torch.empty_like(e)
        if bool(hit.any()):
            found = [c for c in cached if c is not None]
            h[hit] = torch.stack([c[0] for c in found])
            cache.set_first_slot(env_rows[hit], torch.stack([c[1] for c in found], 1),
                                 torch.stack([c[2] for c in found], 1))
            self.hits += len(found)
            for k, c in zip(keys, cached, strict=True):
                if c is not None:
                    self.entries.move_to_end(k)
        if not bool(hit.all()):
            miss = (~hit).nonzero().squeeze(-1)
            fresh = run(e[miss], length[miss], env_rows[miss])
            h[miss] = fresh
            k, v = cache.first_slot(env_rows[miss])
            for i, key in enumerate(keys[j] for j in miss.tolist()):
                self.entries[key] = (fresh[i].clone(), k[:, i].clone(), v[:, i].clone())
                self.entries.move_to_end(key)
            while len(self.entries) > self.size:
                self.entries.popitem(last=False)
        return h
