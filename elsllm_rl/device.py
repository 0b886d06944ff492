"""Where the frozen LM, the retrieval and the learner run: ``device=cpu|cuda|cuda:N|auto``."""
from __future__ import annotations

import torch

__all__ = ["DEVICE_CHOICES", "collector_devices", "resolve_device"]

#: the spellings ``resolve_device`` accepts (``cuda:N`` as well)
DEVICE_CHOICES = ("cpu", "cuda", "auto")


def resolve_device(device: str | torch.device | None) -> torch.device:
    """The ``torch.device`` a ``device=`` setting names, checked against this machine.

    ``"auto"`` is the first GPU when ``torch.cuda.is_available()`` and the CPU otherwise;
    ``None`` is the CPU. Environments always step on the CPU: the setting moves the
    modules that are matrix work (the frozen LM, the projection and retrieval, the
    actor-critic and its optimiser).

    Raises:
        ValueError: an unknown device, or a GPU this machine does not have (the message
            says what ``torch.cuda`` sees).

    Examples:
        >>> resolve_device("cpu")
        device(type='cpu')
        >>> resolve_device(None)
        device(type='cpu')
        >>> resolve_device("tpu")
        Traceback (most recent call last):
        ...
        ValueError: device='tpu' is not a device; accepted: cpu, cuda, cuda:N (a GPU index), auto
    """
    if device is None:
        return torch.device("cpu")
    if isinstance(device, torch.device):
        spec = str(device)
    else:
        spec = str(device).strip().lower()
    if spec == "auto":
        return resolve_device("cuda") if torch.cuda.is_available() else torch.device("cpu")
    try:
        resolved = torch.device(spec)
    except RuntimeError:
        resolved = None
    if resolved is None or resolved.type not in ("cpu", "cuda"):
        raise ValueError(f"device={device!r} is not a device; accepted: cpu, cuda, cuda:N (a GPU index), auto")
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
            raise ValueError(
                f"device={device!r}: no GPU is visible to torch (torch {torch.__version__}, {build}); "
                "use device=cpu or device=auto"
            )
        count = torch.cuda.device_count()
        if resolved.index is None:
            resolved = torch.device("cuda", torch.cuda.current_device())  # compares equal to tensors' devices
        elif resolved.index >= count:
            raise ValueError(f"device={device!r}: this machine has {count} GPU(s), cuda:0..cuda:{count - 1}")
    return resolved


def collector_devices(device: torch.device) -> dict:
    """The TorchRL collector's device arguments for a learner on ``device``.

    Envs step on the CPU, the policy runs on ``device`` and the batch is stored there for
    the update. On the CPU: nothing (the collector's defaults, no copies).

    Examples:
        >>> collector_devices(torch.device("cpu"))
        {}
    """
    if device.type == "cpu":
        return {}
    return {"env_device": "cpu", "policy_device": device, "storing_device": device}
