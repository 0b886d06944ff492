"""The training command line (recipes/train.py) as a user meets it: one-line errors, nothing
overwritten, kill and resume."""
from __future__ import annotations

import csv
import hashlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from elsllm_rl.training.cli import main as train_main
from tests.scripts import run_script

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = [
    "env_options={obs_mode: symbolic}", "lm=tiny", "window=16", "num_envs=2", "rollout_len=16",
    "minibatches=2", "epochs=1", "features=16", "progress=false",
]


def _digest(run_dir: pathlib.Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(run_dir.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny PPO run to resume from."""
    run_dir = tmp_path_factory.mktemp("runs") / "ppo_run"
    code = train_main(["agent=ppo", "total_frames=32", f"run_dir={run_dir}", *TINY])
    assert code == 0
    return run_dir


BAD = {
    "unknown env id": (["env=DoorKey-9x9"], "unknown env id 'DoorKey-9x9'"),
    "missing LM directory": (["lm=/no/such/model"], "lm='/no/such/model'"),
    "negative beta": (["beta=-0.5"], "beta must be a number >= 0"),
    "unknown config key": (["betta=1"], "unknown config key 'betta'"),
    "unknown agent": (["agent=ppo2"], "unknown agent 'ppo2'; accepted: elsllm, ppo"),
    "non-numeric total_frames": (["total_frames=lots"], "total_frames must be a positive integer, got 'lots'"),
    "window=0": (["window=0"], "window must be a positive integer, got 0"),
    "num_workers=0": (["num_workers=0"], "num_workers must be a positive integer, got 0"),
    "YAML slip in a mapping": (["env_options={obs_mode:symbolic}"], 'write env_options="{obs_mode: symbolic}"'),
    "unclosed mapping": (["env_options={obs_mode: symbolic"], "is not valid YAML"),
    "unknown env option": (["env_options={colour: red}"], "unknown option(s) ['colour']"),
    "not key=value": (["DoorKey-5x5"], "is not key=value"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_and_a_non_zero_exit(case, capsys, tmp_path):
    args, expected = BAD[case]
    code = train_main([*TINY, f"run_dir={tmp_path / 'r'}", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert err.startswith("train.py: error: ") and expected in err, err
    assert not (tmp_path / "r").exists(), "a run that failed to start must not create its directory"


@pytest.mark.parametrize("other", [["agent=elsllm"], ["env=Unlock"]])
def test_resume_from_another_agent_or_env_is_refused_and_overwrites_nothing(finished_run, other, capsys):
    before = _digest(finished_run)
    code = train_main(["agent=ppo", f"resume={finished_run}", *TINY, *other])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "a resumed run keeps its config.json" in err and ("agent:" in err or "env:" in err)
    assert _digest(finished_run) == before


def test_a_new_run_in_a_finished_run_dir_is_refused(finished_run, capsys):
    before = _digest(finished_run)
    code = train_main(["agent=ppo", f"run_dir={finished_run}", *TINY])
    err = capsys.readouterr().err.strip()
    assert code == 2 and f"pass resume={finished_run}" in err
    assert _digest(finished_run) == before


def test_the_cli_prints_one_line_and_debug_shows_the_traceback(tmp_path):
    run = ["recipes/train.py", "beta=-1", f"run_dir={tmp_path}/r"]
    res = run_script(*run)
    assert res.returncode == 2 and res.stderr.strip() == "train.py: error: beta must be a number >= 0, got -1"
    res = run_script(*run, "--debug")
    assert res.returncode != 0 and "Traceback" in res.stderr


def _rows(run_dir):
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.mark.long
def test_a_run_killed_mid_way_resumes_without_repeated_or_missing_rows(tmp_path):
    run_dir = tmp_path / "killed"
    args = [sys.executable, "recipes/train.py", "agent=elsllm", "total_frames=640", "checkpoint_every=1",
            f"run_dir={run_dir}", *TINY]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            if (run_dir / "checkpoint.pt").exists() and (run_dir / "metrics.csv").exists() and len(_rows(run_dir)) >= 4:
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.05)
        else:
            pytest.fail("no checkpoint within the time limit")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = len(_rows(run_dir))
    assert killed_at < 20 and not (run_dir / "summary.json").exists()
    res = subprocess.run([sys.executable, "recipes/train.py", "agent=elsllm", "total_frames=640",
                          "checkpoint_every=1", f"resume={run_dir}", *TINY],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = _rows(run_dir)
    assert [int(r["iteration"]) for r in rows] == list(range(1, 21))
    assert [int(r["frames"]) for r in rows] == [32 * i for i in range(1, 21)]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 640
