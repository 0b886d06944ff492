"""The linear layer of a one-token LM step, in float32, bfloat16 or int8."""
from __future__ import annotations

import pathlib
import warnings

import torch

__all__ = ["LM_DTYPES", "DecodeLinear", "check_lm_dtype", "cpu_supports_bf16"]

#: the weight precisions of the step's linear layers
LM_DTYPES = ("float32", "bfloat16", "int8")


def cpu_supports_bf16() -> bool:
    """Whether this CPU has native bf16 matrix instructions (AVX512-BF16 or AMX).

    Without them, bf16 matmuls are emulated and slower than float32.
    """
    try:
        flags = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return any(f in flags for f in (" avx512_bf16", " amx_bf16"))


def check_lm_dtype(lm_dtype: str, device: torch.device) -> None:
    """Raises ``ValueError`` for an unknown precision, or int8 off the CPU."""
    if lm_dtype not in LM_DTYPES:
        raise ValueError(f"lm_dtype must be one of {LM_DTYPES}, got {lm_dtype!r}")
    if lm_dtype == "int8" and torch.device(device).type != "cpu":
        raise ValueError(
            f"lm_dtype='int8' runs on the CPU only (fbgemm dynamic quantization); the LM is on {device}: "
            "use lm_dtype=bfloat16 on a GPU"
        )


class DecodeLinear:
    """``x @ W^T + b`` for the few rows of a step, float32 in and out.

    ``float32``: the weight transposed to ``(in, out)`` and contiguous, so ``addmm`` reads
    it in order (faster than ``F.linear`` on the ``(out, in)`` layout at a handful of
    rows). ``bfloat16``: the same in bf16, accumulated in float32 by the BLAS.
    ``int8``: per-output-channel symmetric int8 weights with dynamic per-batch activation
    quantization (``torch.ao``'s dynamic linear, fbgemm).

    Examples:
        >>> w, b = torch.randn(3, 4), torch.zeros(3)
        >>> bool(torch.allclose(DecodeLinear(w, b)(torch.ones(2, 4)), torch.ones(2, 4) @ w.T))
        True
    """

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, dtype: str = "float32"):
        self.dtype = dtype
        self.bias = bias
        if dtype == "float32":
            self.weight_t = weight.t().contiguous()
        elif dtype == "bfloat16":
            self.weight_t = weight.t().contiguous().to(torch.bfloat16)
        elif dtype == "int8":
            w = weight.detach().float().contiguous()
            scales = (w.abs().amax(dim=1) / 127.0).clamp_min(1e-12).double()
            with warnings.catch_warnings():  # torch marks the quantized-tensor constructors deprecated
                warnings.simplefilter("ignore")
                q = torch.quantize_per_channel(w, scales, torch.zeros_like(scales, dtype=torch.long), 0, torch.qint8)
            self.packed = torch.ops.quantized.linear_prepack(q, bias.detach().float())
        else:
            raise ValueError(f"lm_dtype must be one of {LM_DTYPES}, got {dtype!r}")

    def tensors(self) -> dict[str, torch.Tensor]:
        """The tensors it holds (where they live is where the step runs)."""
        if self.dtype == "int8":
            return {"bias": self.bias}
        return {"weight_t": self.weight_t, "bias": self.bias}

    def __call__(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        """``x W^T + b`` (``+ residual``)."""
        if self.dtype == "float32":
            if residual is None:
                return torch.addmm(self.bias, x, self.weight_t)
            return torch.addmm(residual, x, self.weight_t).add_(self.bias)
        if self.dtype == "bfloat16":
            y = torch.mm(x.to(torch.bfloat16), self.weight_t).float().add_(self.bias)
        else:
            y = torch.ops.quantized.linear_dynamic(x.contiguous(), self.packed, False)
        return y if residual is None else y.add_(residual)
