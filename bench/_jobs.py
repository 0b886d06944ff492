"""Running one side-by-side run as a subprocess, its output in ``<run_dir>.log``."""
from __future__ import annotations

import pathlib
import subprocess


def run_logged(cmd: list[str], run_dir: pathlib.Path, cwd: pathlib.Path) -> int:
    """Runs ``cmd`` in ``cwd`` with its output appended to ``<run_dir>.log``; returns its exit code."""
    print(" ".join(cmd), flush=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir.with_suffix(".log"), "a") as f:
        code = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=cwd)
    print(f"{'finished' if code == 0 else f'FAILED ({code})'}: {run_dir}", flush=True)
    return code
