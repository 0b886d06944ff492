"""Deep Transformer Q-Network (Esslinger, Platt and Amato 2022): a causal transformer over
the last K observations, Q-values at every position of the context."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from elsllm_rl.modules.encoders import ObservationEncoder

__all__ = ["NETWORKS", "DTQNContextActor", "DTQNSequenceQ", "DTQNetwork", "ReferenceDTQNetwork", "make_dtqn_network"]

#: ``reference``: the reference code's network (:class:`ReferenceDTQNetwork`); ``prenorm``:
#: this project's earlier one (:class:`DTQNetwork`), which Figure 6's committed DTQN runs used
NETWORKS = ("reference", "prenorm")


def _bounds(obs_shape, obs_low, obs_high, gating: str) -> tuple[tuple[int, ...], torch.Tensor, torch.Tensor]:
    """One observation's shape and its bounds expanded to it; the gating name checked."""
    if gating not in ("residual", "gru"):
        raise ValueError(f"DTQN gating must be 'residual' or 'gru', got {gating!r}")
    obs_shape = tuple(int(s) for s in obs_shape)
    return obs_shape, torch.as_tensor(obs_low).expand(obs_shape), torch.as_tensor(obs_high).expand(obs_shape)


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
        obs_shape, low, high = _bounds(obs_shape, obs_low, obs_high, gating)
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


class _ReferenceGRUGate(nn.Module):
    """``dtqn/networks/gates.py`` ``GRUGate`` (its parameter names). Its ``init_bias`` sets
    ``w_z``'s bias to -2, but ``DTQN.__init__`` then applies ``init_weights``, which zeroes
    every bias: the reference starts it at 0, and so does this port."""

    def __init__(self, dim: int):
        super().__init__()
        self.w_r, self.u_r = nn.Linear(dim, dim, bias=False), nn.Linear(dim, dim, bias=False)
        self.w_z, self.u_z = nn.Linear(dim, dim), nn.Linear(dim, dim, bias=False)
        self.w_g, self.u_g = nn.Linear(dim, dim, bias=False), nn.Linear(dim, dim, bias=False)

    def forward(self, x, y):
        z = torch.sigmoid(self.w_z(y) + self.u_z(x))
        r = torch.sigmoid(self.w_r(y) + self.u_r(x))
        h = torch.tanh(self.w_g(y) + self.u_g(r * x))
        return (1.0 - z) * x + z * h


class _ReferenceLayer(nn.Module):
    """``dtqn/networks/transformer.py`` ``TransformerLayer``: post-norm, ReLU on the
    attention's and the feed-forward's outputs before each gate."""

    def __init__(self, dim: int, heads: int, attn_gate: nn.Module, mlp_gate: nn.Module):
        super().__init__()
        self.layernorm1, self.layernorm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(dim, 4 * dim), nn.ReLU(), nn.Linear(4 * dim, dim))
        self.attn_gate, self.mlp_gate = attn_gate, mlp_gate

    def forward(self, x, causal, padding):
        y, _ = self.attention(x, x, x, attn_mask=causal, key_padding_mask=padding, need_weights=False)
        x = self.layernorm1(self.attn_gate(x, torch.relu(y)))
        return self.layernorm2(self.mlp_gate(x, torch.relu(self.ffn(x))))


class ReferenceDTQNetwork(nn.Module):
    """The reference code's DTQN (kevslinger/DTQN@9f8d72b ``dtqn/networks/dtqn.py``, ``DTQN``
    with ``action_dim=0``, ``pos="learned"``, ``identity=False``, no bag), its parameters
    under its names, so that its ``state_dict`` loads here (``tests/fixtures/dtqn``).

    An integer grid (MiniGrid's symbolic view) is embedded as the reference embeds a
    discrete observation: one ``nn.Embedding`` of ``max(obs_high) + 1`` values shared by
    every feature, flattened and projected to ``dim``; images go through the PPO agents' CNN
    (the reference's image representation is not ported). Weights start as its
    ``torch_utils.init_weights`` sets them (normal 0.02, zero biases, positions zero).
    Padded positions (after the real steps) only follow real ones under the causal mask,
    so they change no real position's Q-values.

    Args:
        obs_shape, obs_low, obs_high, num_actions, context, dim, layers, heads, obs_embed,
            gating: as :class:`DTQNetwork`'s.

    Examples:
        >>> import torch
        >>> net = ReferenceDTQNetwork((7, 7, 3), 0, torch.tensor([10, 5, 2]), num_actions=7, context=5, dim=16, heads=2)
        >>> obs = torch.randint(0, 3, (2, 5, 7, 7, 3), dtype=torch.uint8)
        >>> net(obs, torch.ones(2, 5, dtype=torch.bool)).shape
        torch.Size([2, 5, 7])
    """

    def __init__(
        self, obs_shape, obs_low, obs_high, num_actions: int, context: int = 50, dim: int = 128,
        layers: int = 2, heads: int = 8, obs_embed: int = 8, gating: str = "residual",
    ):
        super().__init__()
        obs_shape, low, high = _bounds(obs_shape, obs_low, obs_high, gating)
        self.obs_shape, self.context = obs_shape, context
        self.integer_grid = bool((high - low).max() <= 16 and not high.dtype.is_floating_point and low.min() >= 0)
        if self.integer_grid:
            features = int(torch.tensor(obs_shape).prod())
            self.obs_embedding = nn.Sequential(nn.Embedding(int(high.max()) + 1, obs_embed), nn.Flatten(start_dim=-2),
                                               nn.Linear(obs_embed * features, dim))
        else:
            self.encoder = ObservationEncoder(obs_shape, low, high, features=dim)
        self.position_embedding = nn.Parameter(torch.zeros(1, context, dim))
        # the reference builds the two gates once and hands the same pair to every layer
        # (``DTQN.__init__``): with GRU gating the layers share their gates' weights
        attn_gate = _ReferenceGRUGate(dim) if gating == "gru" else _Residual()
        mlp_gate = _ReferenceGRUGate(dim) if gating == "gru" else _Residual()
        self.transformer_layers = nn.ModuleList(_ReferenceLayer(dim, heads, attn_gate, mlp_gate)
                                                for _ in range(layers))
        self.ffn = nn.Sequential(nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, num_actions))
        self.apply(_reference_init)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        b, t = obs.shape[:2]
        if self.integer_grid:
            return self.obs_embedding(obs.reshape(b, t, -1).to(torch.long))
        return self.encoder(obs)

    def forward(self, obs: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """As :meth:`DTQNetwork.forward`."""
        t = obs.shape[1]
        if t > self.context:
            raise ValueError(f"DTQN context is {self.context} positions, got sequences of {t}")
        x = self.embed(obs) + self.position_embedding[:, :t]
        causal = torch.ones(t, t, dtype=torch.bool, device=x.device).triu(1)
        for layer in self.transformer_layers:
            x = layer(x, causal, ~mask)
        return self.ffn(x)

    def load_reference_state_dict(self, state: dict) -> None:
        """Loads a reference ``DTQN``'s ``state_dict`` (its causal masks, kept there as
        parameters, are left out; its position table is ``position_embedding.position_encoding``)."""
        renamed = {}
        for key, value in state.items():
            if key.endswith("attn_mask"):
                continue
            key = key.replace("obs_embedding.observation_embedding.", "obs_embedding.")
            key = key.replace("position_embedding.position_encoding", "position_embedding")
            renamed[key] = value
        self.load_state_dict(renamed)


def _reference_init(module: nn.Module) -> None:
    """``utils/torch_utils.py`` ``init_weights``."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        module.weight.data.normal_(mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            module.bias.data.zero_()
    elif isinstance(module, nn.MultiheadAttention):
        module.in_proj_weight.data.normal_(mean=0.0, std=0.02)
        module.out_proj.weight.data.normal_(mean=0.0, std=0.02)
        module.in_proj_bias.data.zero_()
    elif isinstance(module, nn.LayerNorm):
        module.bias.data.zero_()
        module.weight.data.fill_(1.0)


def make_dtqn_network(network: str, *args, **kwargs) -> nn.Module:
    """The DTQN network named ``network`` (:data:`NETWORKS`)."""
    if network not in NETWORKS:
        raise ValueError(f"dtqn_network must be one of {', '.join(NETWORKS)}, got {network!r}")
    return (ReferenceDTQNetwork if network == "reference" else DTQNetwork)(*args, **kwargs)
