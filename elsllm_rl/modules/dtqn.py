"""Deep Transformer Q-Network (Esslinger, Platt and Amato 2022): a causal transformer over
the last K observations, Q-values at every position of the context."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from elsllm_rl.modules.encoders import ObservationEncoder

__all__ = ["DTQNContextActor", "DTQNSequenceQ", "DTQNetwork"]


class _GRUGate(nn.Module):
    """GTrXL's gating: ``(1 - z) * x + z * h`` in place of the residual ``x + y``."""

    def __init__(self, dim: int, bias: float = 2.0):
        super().__init__()
        self.wr, self.ur = nn.Linear(dim, dim, bias=False), nn.Linear(dim, dim, bias=False)
        self.wz, self.uz = nn.Linear(dim, dim, bias=False), nn.Linear(dim, dim, bias=False)
        self.wg, self.ug = nn.Linear(dim, dim, bias=False), nn.Linear(dim, dim, bias=False)
        self.bias = nn.Parameter(torch.full((dim,), bias))

    def forward(self, x, y):
        r = torch.sigmoid(self.wr(y) + self.ur(x))
        z = torch.sigmoid(self.wz(y) + self.uz(x) - self.bias)
        h = torch.tanh(self.wg(y) + self.ug(r * x))
        return (1 - z) * x + z * h


class _Residual(nn.Module):
    def forward(self, x, y):
        return x + y


class _DTQNLayer(nn.Module):
    def __init__(self, dim: int, heads: int, gating: str):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.ReLU(), nn.Linear(4 * dim, dim))
        self.gate1 = _GRUGate(dim) if gating == "gru" else _Residual()
        self.gate2 = _GRUGate(dim) if gating == "gru" else _Residual()

    def forward(self, x, causal, padding):
        y = self.norm1(x)
        y, _ = self.attention(y, y, y, attn_mask=causal, key_padding_mask=padding, need_weights=False)
        x = self.gate1(x, y)
        return self.gate2(x, self.mlp(self.norm2(x)))


class DTQNetwork(nn.Module):
    """Observation embedding, learned positions, causal transformer layers, a Q head.

    Grid observations with small integer ranges (MiniGrid's symbolic view) are embedded
    per cell feature (``obs_embed`` dims each, as DTQN does for grid worlds) and projected
    to ``dim``; images go through the same CNN as the PPO agents.

    Args:
        obs_shape: one observation's shape.
        obs_low: lower bounds (the spec's). obs_high: upper bounds.
        num_actions: Q-values per position.
        context: K, the number of positions.
        dim: d_model. layers: transformer layers. heads: attention heads.
        obs_embed: per-feature embedding width for integer grids.
        gating: ``"residual"`` (DTQN's default combination) or ``"gru"`` (GTrXL's gate).

    Examples:
        >>> import torch
        >>> net = DTQNetwork((7, 7, 3), 0, torch.tensor([10, 5, 2]), num_actions=7, context=5)
        >>> obs = torch.randint(0, 3, (2, 5, 7, 7, 3), dtype=torch.uint8)
        >>> net(obs, torch.ones(2, 5, dtype=torch.bool)).shape
        torch.Size([2, 5, 7])
    """

    def __init__(
        self, obs_shape, obs_low, obs_high, num_actions: int, context: int = 50, dim: int = 128,
        layers: int = 2, heads: int = 8, obs_embed: int = 8, gating: str = "residual",
    ):
        super().__init__()
        if gating not in ("residual", "gru"):
            raise ValueError(f"DTQN gating must be 'residual' or 'gru', got {gating!r}")
        obs_shape = tuple(int(s) for s in obs_shape)
        low = torch.as_tensor(obs_low).expand(obs_shape)
        high = torch.as_tensor(obs_high).expand(obs_shape)
        self.obs_shape = obs_shape
        self.context = context
        self.integer_grid = bool((high - low).max() <= 16 and not high.dtype.is_floating_point)
        if self.integer_grid:
            span = (high - low).to(torch.long).reshape(-1) + 1  # values per feature
            self.register_buffer("_offsets", torch.cumsum(span, 0) - span)
            self.register_buffer("_low", low.to(torch.long).reshape(-1))
            self.embedding = nn.Embedding(int(span.sum()), obs_embed)
            self.project = nn.Linear(span.numel() * obs_embed, dim)
        else:
            self.encoder = ObservationEncoder(obs_shape, low, high, features=dim)
        self.position = nn.Embedding(context, dim)
        self.layers = nn.ModuleList(_DTQNLayer(dim, heads, gating) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, num_actions)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        b, t = obs.shape[:2]
        if self.integer_grid:
            idx = obs.reshape(b, t, -1).to(torch.long) - self._low + self._offsets
            return self.project(self.embedding(idx).reshape(b, t, -1))
        return self.encoder(obs)

    def forward(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``obs``: ``(B, T, *obs_shape)``, real steps first; ``mask``: ``(B, T)`` real steps.
        Returns ``(B, T, num_actions)``; padded positions hold values that must be ignored."""
        t = obs.shape[1]
        if t > self.context:
            raise ValueError(f"DTQN context is {self.context} positions, got sequences of {t}")
        x = self.embed(obs) + self.position.weight[:t]
        causal = torch.ones(t, t, dtype=torch.bool, device=x.device).triu(1)
        padding = ~mask
        for layer in self.layers:
            x = layer(x, causal, padding)
        return self.head(self.norm(x))


class DTQNSequenceQ(TensorDictModuleBase):
    """Q-values over sampled slices ``(B, T)``: reads ``observation`` and the slice mask."""

    def __init__(self, net: DTQNetwork, obs_key: NestedKey = "observation", mask_key: NestedKey = ("collector", "mask"),
                 out_key: NestedKey = "action_value"):
        super().__init__()
        self.net = net
        self.in_keys = [obs_key, mask_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, mask = (tensordict.get(k) for k in self.in_keys)
        tensordict.set(self.out_keys[0], self.net(obs, mask.bool()))
        return tensordict


class DTQNContextActor(TensorDictModuleBase):
    """Acting: Q-values of the current step from the episode's last K observations.

    Reads the stacked context of :class:`~torchrl.envs.CatFrames` (``K`` frames, oldest
    first, zero padding before the episode start) and the episode step
    (``episode_length``: steps taken so far), moves the real frames to positions
    ``0..n-1`` (as in training slices) and writes ``action_value`` at position ``n-1``.
    """

    def __init__(self, net: DTQNetwork, context_key: NestedKey = "context", step_key: NestedKey = "episode_length",
                 out_key: NestedKey = "action_value"):
        super().__init__()
        self.net = net
        self.in_keys = [context_key, step_key]
        self.out_keys = [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        context, steps = (tensordict.get(k) for k in self.in_keys)
        k, shape = self.net.context, self.net.obs_shape
        # CatFrames stacks along the first observation dim: (*batch, K * H, W, C)
        frames = context.reshape(-1, k, *shape)
        n = frames.shape[0]
        real = (steps.reshape(n).long() + 1).clamp(max=k)  # frames of this episode in the context
        j = torch.arange(k, device=frames.device)
        src = (k - real[:, None] + j[None, :]).clamp(max=k - 1)  # left-align the real frames
        aligned = frames[torch.arange(n, device=frames.device)[:, None], src]
        mask = j[None, :] < real[:, None]
        q = self.net(aligned, mask)
        current = q[torch.arange(n, device=q.device), real - 1]
        tensordict.set(self.out_keys[0], current.reshape(*tensordict.batch_size, -1))
        return tensordict
