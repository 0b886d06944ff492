"""Trainable perceptual encoders of the current observation."""
from __future__ import annotations

import contextlib

import torch
from torch import nn

__all__ = ["ImpalaCNN", "ObservationEncoder", "VisionTransformer", "encoder_kind_for"]

_KINDS = ("minigrid_symbolic", "grid_rgb", "minigrid_rgb", "impala", "vit", "flat")


def encoder_kind_for(obs_shape: tuple[int, ...]) -> str:
    """Picks the CNN for an observation shape (``HWC`` for grids, ``CHW`` for Procgen).

    ``(7, 7, 3)``: MiniGrid's symbolic grid; ``(9, 9, 3)`` (or any side < 16): a small grid
    CNN; ``(56, 56, 3)``: MiniGrid's RGB view; ``(3, 64, 64)``: Procgen, the IMPALA CNN.
    """
    if len(obs_shape) != 3:
        raise ValueError(f"the encoder expects an image observation (3 dims), got shape {obs_shape}")
    if obs_shape[0] == 3 and obs_shape[-1] != 3:
        return "impala"
    h = obs_shape[0]
    if obs_shape == (7, 7, 3):
        return "minigrid_symbolic"
    if h < 16:
        return "grid_rgb"
    return "minigrid_rgb"


class _ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.conv0 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x):
        return x + self.conv1(torch.relu(self.conv0(torch.relu(x))))


class ImpalaCNN(nn.Module):
    """The IMPALA CNN (Espeholt et al. 2018) used by Procgen agents: 3 stages of
    conv, max-pool and two residual blocks (16, 32, 32 channels)."""

    def __init__(self, in_channels: int = 3, channels: tuple[int, ...] = (16, 32, 32)):
        super().__init__()
        layers = []
        for out in channels:
            layers += [
                nn.Conv2d(in_channels, out, 3, padding=1),
                nn.MaxPool2d(3, stride=2, padding=1),
                _ResidualBlock(out),
                _ResidualBlock(out),
            ]
            in_channels = out
        layers += [nn.ReLU(), nn.Flatten()]
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


class VisionTransformer(nn.Module):
    """A small ViT: non-overlapping patches, learned positions, a CLS token, pre-LN encoder.

    Args:
        chw: input shape ``(C, H, W)``.
        patch: patch side (defaults: 1 for sides under 16, else 8, so 56x56 gives 49 patches).
        dim: token width. depth: encoder layers. heads: attention heads.
    """

    def __init__(self, chw, patch: int | None = None, dim: int = 64, depth: int = 2, heads: int = 4):
        super().__init__()
        c, h, w = chw
        patch = patch or (1 if min(h, w) < 16 else 8)
        if h % patch or w % patch:
            raise ValueError(f"ViT patch {patch} does not divide the observation {h}x{w}")
        self.embed = nn.Conv2d(c, dim, patch, stride=patch)
        n = (h // patch) * (w // patch)
        self.cls = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos = nn.Parameter(torch.randn(1, n + 1, dim) * 0.02)
        layer = nn.TransformerEncoderLayer(dim, heads, 4 * dim, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, depth)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x):
        tokens = self.embed(x).flatten(2).transpose(1, 2)
        tokens = torch.cat([self.cls.expand(x.shape[0], -1, -1), tokens], 1) + self.pos
        return self.norm(self.encoder(tokens)[:, 0])


class ObservationEncoder(nn.Module):
    """Scales a ``uint8`` observation to [0, 1] by its spec bounds and encodes it.

    Args:
        obs_shape: the observation's shape without batch dims (``HWC`` grids, ``CHW``
            Procgen).
        obs_low: lower bound per value (broadcastable to ``obs_shape``), e.g. the spec's.
        obs_high: upper bound per value; the symbolic MiniGrid grid uses its true ranges.
        features: output width.
        kind: ``"auto"`` (a CNN chosen by shape, see :func:`encoder_kind_for`),
            ``"minigrid_symbolic"``, ``"grid_rgb"``, ``"minigrid_rgb"``, ``"impala"``,
            ``"vit"`` (:class:`VisionTransformer`) or ``"flat"``: no network, the scaled
            observation flattened (SB3's ``FlattenExtractor``; its width is the
            observation's size and ``features`` is ignored).

    Examples:
        >>> import torch
        >>> enc = ObservationEncoder((56, 56, 3), 0, 255, features=256)
        >>> enc(torch.randint(0, 256, (4, 56, 56, 3), dtype=torch.uint8)).shape
        torch.Size([4, 256])
    """

    def __init__(self, obs_shape, obs_low, obs_high, features: int = 256, kind: str = "auto"):
        super().__init__()
        obs_shape = tuple(int(s) for s in obs_shape)
        kind = encoder_kind_for(obs_shape) if kind == "auto" else kind
        if kind not in _KINDS:
            raise ValueError(f"encoder kind must be 'auto' or one of {_KINDS}, got {kind!r}")
        self.kind = kind
        self.obs_shape = obs_shape
        self.channels_last = obs_shape[0] != 3 or obs_shape[-1] == 3
        low = torch.as_tensor(obs_low, dtype=torch.float32).expand(obs_shape).contiguous()
        span = (torch.as_tensor(obs_high, dtype=torch.float32).expand(obs_shape) - low).clamp_min(1e-8)
        # contiguous: weight-sync backends (Gloo's broadcast) send buffers as they are laid out
        self.register_buffer("_low", low)
        self.register_buffer("_inv_span", (1.0 / span).contiguous())
        c = obs_shape[-1] if self.channels_last else obs_shape[0]
        if kind == "minigrid_symbolic":  # the RL-zoo / torch-ac MiniGrid CNN
            trunk = nn.Sequential(
                nn.Conv2d(c, 16, 2), nn.ReLU(), nn.MaxPool2d(2), nn.Conv2d(16, 32, 2), nn.ReLU(),
                nn.Conv2d(32, 64, 2), nn.ReLU(), nn.Flatten(),
            )
        elif kind == "grid_rgb":
            trunk = nn.Sequential(
                nn.Conv2d(c, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 64, 3), nn.ReLU(),
                nn.Conv2d(64, 64, 3), nn.ReLU(), nn.Flatten(),
            )
        elif kind == "minigrid_rgb":  # Nature-style CNN on the 56x56 view
            trunk = nn.Sequential(
                nn.Conv2d(c, 32, 8, stride=4), nn.ReLU(), nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
                nn.Conv2d(64, 64, 3), nn.ReLU(), nn.Flatten(),
            )
        elif kind == "impala":
            trunk = ImpalaCNN(c)
        elif kind == "vit":
            trunk = VisionTransformer(self._chw(obs_shape))
        else:
            trunk = nn.Flatten()
        with torch.no_grad():
            flat = trunk(torch.zeros(1, *self._chw(obs_shape))).shape[-1]
        self.trunk = trunk
        if kind == "flat":
            self.head, self.features = nn.Identity(), flat
        else:
            self.head = nn.Sequential(nn.Linear(flat, features), nn.ReLU())
            self.features = features
        # CHW frames (Procgen) go through the convolutions in NHWC memory, which oneDNN's CPU
        # kernels prefer: 1.6x faster forward + backward (bench/impala_cnn.py); the weights stay
        # contiguous. HWC grids are already NHWC after their permute.
        self.nhwc_input = not self.channels_last

    def _chw(self, shape):
        return (shape[2], shape[0], shape[1]) if self.channels_last else shape

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[: obs.ndim - 3]
        x = (obs.reshape(-1, *self.obs_shape).to(torch.float32) - self._low) * self._inv_span
        if self.kind == "flat":  # in the observation's own layout, as SB3's FlattenExtractor
            return x.reshape(*lead, self.features)
        if self.channels_last:
            x = x.permute(0, 3, 1, 2)
        elif self.nhwc_input:
            # inside torch.vmap (GAE's batched value pass), which has no NHWC, it stays NCHW
            with contextlib.suppress(RuntimeError):
                x = x.contiguous(memory_format=torch.channels_last)
        return self.head(self.trunk(x)).reshape(*lead, self.features)
