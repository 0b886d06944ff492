"""Keeps the Procgen extra's legacy ``gym`` from printing on import.

TorchRL's ``torchrl.envs`` imports ``procgen`` whenever it is installed, and ``procgen``
imports the legacy ``gym``, whose ``__init__`` prints a four-line deprecation notice to
stderr. This project uses gymnasium everywhere except inside Procgen, so that notice
says nothing to its users: it is swallowed here, once, before anything imports TorchRL.
"""
from __future__ import annotations

import contextlib
import importlib.util
import io
import sys

__all__ = ["import_legacy_gym_quietly"]


def import_legacy_gym_quietly() -> None:
    """Imports the legacy ``gym`` (if installed and not yet imported) with its stderr notice swallowed."""
    if "gym" in sys.modules or importlib.util.find_spec("gym") is None:
        return
    with contextlib.redirect_stderr(io.StringIO()):
        import gym  # noqa: F401
