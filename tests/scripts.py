"""Run a recipe or bench script inside the test process, as ``python SCRIPT ARGS`` would.

A fresh interpreter costs several seconds of imports (torch, torchrl, gymnasium) per call;
a test that checks what a script prints or how it fails does not need one. Tests that do
(a killed run, an import that must print nothing, an installed wheel) keep ``subprocess``.
"""
from __future__ import annotations

import contextlib
import io
import os
import pathlib
import random
import runpy
import sys
import traceback
from dataclasses import dataclass

import numpy as np
import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]


@dataclass
class Ran:
    """What a script run left: its exit code and what it wrote, like ``subprocess.CompletedProcess``."""

    returncode: int
    stdout: str
    stderr: str


def run_script(script: str, *args: object) -> Ran:
    """Runs ``ROOT/script`` as ``__main__`` with ``args`` as its command line, from the repository
    root, with its folder first on ``sys.path`` (as the interpreter puts it); an uncaught
    exception is a traceback on stderr and exit code 1. ``sys.argv``, ``sys.path``, the working
    directory, torch's thread count and the random generators (torch's, numpy's, Python's) are
    restored after, so the tests after it in the same worker see none of its settings."""
    out, err = io.StringIO(), io.StringIO()
    argv, path, cwd, threads = sys.argv, list(sys.path), os.getcwd(), torch.get_num_threads()
    sys.argv = [str(ROOT / script), *map(str, args)]
    sys.path.insert(0, str((ROOT / script).parent))
    os.chdir(ROOT)
    code = 0
    states = random.getstate(), np.random.get_state()
    try:
        with torch.random.fork_rng(devices=[]), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                runpy.run_path(str(ROOT / script), run_name="__main__")
            except SystemExit as stop:
                if stop.code is None or isinstance(stop.code, int):
                    code = stop.code or 0
                else:  # sys.exit("message"): the interpreter prints it and exits 1
                    print(stop.code, file=sys.stderr)
                    code = 1
            except Exception:  # what the interpreter would print
                traceback.print_exc()
                code = 1
    finally:
        sys.argv, sys.path[:] = argv, path
        os.chdir(cwd)
        torch.set_num_threads(threads)
        random.setstate(states[0])
        np.random.set_state(states[1])
    return Ran(code, out.getvalue(), err.getvalue())
