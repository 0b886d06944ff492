from __future__ import annotations

import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = [
    "env_options={obs_mode: symbolic}", "lm=tiny", "window=16", "num_envs=2", "rollout_len=16",
    "minibatches=2", "epochs=1", "features=16", "lstm_hidden=16",
]


def _py(*args, timeout=300):
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_train_py_prints_the_result_and_rejects_bad_keys(tmp_path):
    res = _py("recipes/train.py", "agent=elsllm", "env=DoorKey-5x5", "total_frames=64", f"run_dir={tmp_path}/r",
              "progress=false", *TINY)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "run directory:" in res.stdout and "curves:" in res.stdout
    bad = _py("recipes/train.py", "agnet=ppo")
    assert bad.returncode == 2 and "unknown config key 'agnet'" in bad.stderr


def test_study_runs_skips_done_runs_and_reports(tmp_path):
    args = ["recipes/study.py", "run", "--envs", "DoorKey-5x5", "--agents", "ppo", "--seeds", "0", "1",
            "--total-frames", "64", "--root", str(tmp_path / "runs"), "--", *TINY]
    res = _py(*args[:-len(TINY) - 1], "--jobs", "2", "--", *TINY)  # two runs at once, one thread each
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert res.stdout.count("finished: ") == 2
    for seed in (0, 1):
        run_dir = tmp_path / "runs" / f"ppo_DoorKey-5x5_s{seed}"
        assert json.loads((run_dir / "config.json").read_text())["threads"] == 1
        assert "run directory:" in (run_dir / "study.log").read_text()
    again = _py(*args)
    assert again.stdout.count("done already") == 2
    out = tmp_path / "results"
    rep = _py("recipes/study.py", "report", "--root", str(tmp_path / "runs"), "--out", str(out))
    assert rep.returncode == 0, rep.stderr[-2000:]
    table = (out / "README.md").read_text()
    assert "| DoorKey-5x5 | ppo | 2 | 64 |" in table
    assert "never (0/2) |" in table  # 64 frames reach no return of 0.8
    assert (out / "curves_DoorKey-5x5.png").is_file()
    assert json.loads((out / "ppo_DoorKey-5x5_s1" / "summary.json").read_text())["seed"] == 1


def test_plot_py(tmp_path):
    _py("recipes/train.py", "agent=ppo", "env=DoorKey-5x5", "total_frames=64", f"run_dir={tmp_path}/r", "progress=false", *TINY)
    res = _py("recipes/plot.py", f"{tmp_path}/r", "--out", f"{tmp_path}/c.png")
    assert res.returncode == 0 and (tmp_path / "c.png").is_file()
    missing = _py("recipes/plot.py", f"{tmp_path}/nothing", "--out", f"{tmp_path}/d.png")
    assert missing.returncode == 2 and "not a run directory" in missing.stderr
