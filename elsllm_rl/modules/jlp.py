"""The Johnson-Lindenstrauss projection (JLP) of ELSLLM."""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

__all__ = ["JohnsonLindenstraussProjection", "jl_failure_bound"]

_SCALES = ("paper", "jl")


def jl_failure_bound(eps: float, d_emb: int) -> float:
    """The paper's ``delta(eps, d_emb) = 2 exp(-d_emb (eps^2/2 - eps^3/3) / 2)``.

    The probability that a fixed difference vector's squared norm is distorted by more
    than a factor ``1 +- eps`` is at most this bound.
    """
    if not 0 < eps < 1:
        raise ValueError(f"eps must be in (0, 1), got {eps}")
    return 2.0 * math.exp(-d_emb * (eps**2 / 2 - eps**3 / 3) / 2)


class JohnsonLindenstraussProjection(TensorDictModuleBase):
    """``q = P x``: a fixed Gaussian random projection into the LM's embedding space.

    ``P`` has shape ``(d_emb, d_in)`` and is drawn once from ``seed``; it is a buffer and is
    never trained. Two variances are offered:

    - ``scale="paper"`` (default, the ELSLLM paper's): entries ~ N(0, d_in / d_emb), so
      ``E||P d||^2 = d_in ||d||^2``;
    - ``scale="jl"`` (the JL lemma, HELM's std ``1/sqrt(d_emb)``): entries ~ N(0, 1/d_emb),
      so ``E||P d||^2 = ||d||^2``.

    :attr:`norm_factor` is that expected factor ``c = d_emb * variance``. The scale acts
    on the Hopfield retrieval like a temperature: with the dot-product similarity the
    scores ``beta * E q`` grow with ``sqrt(c)``, so the paper's scale at a given ``beta``
    behaves like the JL scale at ``beta * sqrt(d_in)``. With cosine similarity the scale
    cancels.

    Args:
        in_features: ``d_in = d_a + d_o``, the token size.
        out_features: ``d_emb``, the LM's embedding width.
        scale: ``"paper"`` or ``"jl"``.
        seed: seed of the generator that draws ``P``.
        in_keys: the token key. Defaults to ``["token"]``.
        out_keys: the query key. Defaults to ``["query"]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> jlp = JohnsonLindenstraussProjection(154, 384, seed=0)
        >>> td = jlp(TensorDict({"token": torch.rand(4, 154)}, batch_size=[4]))
        >>> td["query"].shape
        torch.Size([4, 384])
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        scale: str = "paper",
        seed: int = 0,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ):
        super().__init__()
        if in_features < 1 or out_features < 1:
            raise ValueError(f"JLP dimensions must be positive, got in={in_features}, out={out_features}")
        if scale not in _SCALES:
            raise ValueError(f"JLP scale must be one of {_SCALES}, got {scale!r}")
        self.in_keys = ["token"] if in_keys is None else list(in_keys)
        self.out_keys = ["query"] if out_keys is None else list(out_keys)
        self.in_features = in_features
        self.out_features = out_features
        self.scale = scale
        self.seed = seed
        variance = in_features / out_features if scale == "paper" else 1.0 / out_features
        generator = torch.Generator().manual_seed(int(seed))
        weight = torch.randn(out_features, in_features, generator=generator) * math.sqrt(variance)
        self.register_buffer("weight", weight)

    @property
    def norm_factor(self) -> float:
        """``c = d_emb * variance``, with ``E||P d||^2 = c ||d||^2``."""
        return float(self.in_features) if self.scale == "paper" else 1.0

    def project(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_features:
            raise ValueError(
                f"JLP expects tokens of size {self.in_features} (d_a + d_o), got last dim {x.shape[-1]}"
            )
        return x @ self.weight.T

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.project(tensordict.get(self.in_keys[0])))
        return tensordict

    def extra_repr(self) -> str:
        return (
            f"in_features={self.in_features}, out_features={self.out_features}, scale={self.scale!r}, seed={self.seed}"
        )
