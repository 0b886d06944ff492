"""The recipes as a user meets them: a result printed, a bad argument in one line.

train.py runs in a fresh interpreter, as a user starts it; the other recipes run in this
process (``tests/scripts.py``), which checks the same output without paying the imports again.
"""
from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from tests.experiments.test_study import TINY
from tests.scripts import run_script

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _py(*args, timeout=300):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny PPO run trained by recipes/train.py, and what it printed."""
    run_dir = tmp_path_factory.mktemp("cli") / "r"
    res = _py("recipes/train.py", "agent=ppo", "env=DoorKey-5x5", "total_frames=64", f"run_dir={run_dir}",
              "progress=false", *TINY)
    assert res.returncode == 0, res.stderr[-2000:]
    return run_dir, res.stdout


def test_train_py_prints_the_result_and_plot_py_names_a_missing_run(trained, tmp_path):
    run_dir, printed = trained
    assert "run directory:" in printed and "curves:" in printed
    plot = run_script("recipes/plot.py", str(run_dir), f"{tmp_path}/nothing", "--out", f"{tmp_path}/c.png")
    assert plot.returncode == 2 and "not a run directory" in plot.stderr


def test_evaluate_py_prints_the_intervals_and_names_a_missing_run(trained, tmp_path):
    run_dir, _ = trained
    ev = run_script("recipes/evaluate.py", run_dir, "--episodes", "2", "--json", f"{tmp_path}/e.json")
    assert ev.returncode == 0 and "2 greedy episodes" in ev.stdout and "95% CI" in ev.stdout
    assert (tmp_path / "e.json").is_file()
    bad = run_script("recipes/evaluate.py", tmp_path / "nothing")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "holds no checkpoint.pt" in bad.stderr


def test_the_study_and_reproduce_recipes_name_a_bad_argument(tmp_path):
    bad = run_script("recipes/study.py", "sweep", "run", "--agents", "sac", "--root", str(tmp_path))
    assert bad.returncode == 2 and "agent 'sac' has no grid in the sweep file" in bad.stderr
    dry = run_script("recipes/reproduce.py", "--budget", "cpu", "--only", "fig9")
    assert dry.returncode == 2 and "unknown experiment(s) fig9" in dry.stderr
    limit = run_script("recipes/reproduce.py", "--budget", "cpu", "--dry-run", "--hours", "0")
    assert limit.returncode == 2 and "--hours must be above 0, got 0" in limit.stderr
    # a second experiment after a space is an override, not part of --only: named, not ignored
    two = run_script("recipes/reproduce.py", "--budget", "cpu", "--report-only", "--only", "fig6rgb", "pretraining")
    assert two.returncode == 2 and "'pretraining' is not key=value" in two.stderr
    assert "--only fig6rgb,pretraining" in two.stderr
