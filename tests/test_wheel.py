"""The package as a wheel: built, installed into a fresh environment, and trained from a
directory without the repository (its configs ship inside it)."""
from __future__ import annotations

import pathlib
import site
import subprocess
import sys
import sysconfig
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

TRAIN = """
from elsllm_rl.run import config_dir, load_config
from elsllm_rl.training import train
import elsllm_rl
assert "site-packages" in elsllm_rl.__file__ and {root!r} not in elsllm_rl.__file__, elsllm_rl.__file__
cfg = load_config(["agent=ppo", "env=DoorKey-5x5", "env_options={{obs_mode: symbolic}}", "num_envs=2",
                   "rollout_len=32", "minibatches=2", "epochs=1", "features=16", "total_frames=192",
                   "settings=tuned", "rollout_len=32", "progress=false", "run_dir=run"])
print("frames", train(cfg)["frames"], "configs", config_dir())
"""


@pytest.mark.long
def test_the_wheel_installs_and_trains_from_anywhere(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist),
                    str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel = next(dist.glob("elsllm_rl-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert {f"elsllm_rl/run/configs/{n}.yaml" for n in ("train", "tasks", "tuned", "sweep")} <= set(names)
    assert not any(n.startswith(("recipes/", "tests/")) for n in names)
    env = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, timeout=120)
    python = env / "bin" / "python"
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True,
                   capture_output=True, timeout=300)
    # the dependencies (torch, torchrl, ...) from this environment's site-packages, read as a plain
    # path: its .pth files, the editable install of the repository among them, are not run there
    fresh_site = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                check=True, capture_output=True, text=True).stdout.strip()
    deps = [p for p in site.getsitepackages() if p != sysconfig.get_paths()["stdlib"]]
    pathlib.Path(fresh_site, "project_dependencies.pth").write_text("\n".join(deps) + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    res = subprocess.run([python, "-c", TRAIN.format(root=str(ROOT))], cwd=elsewhere, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "frames 192" in res.stdout and str(ROOT) not in res.stdout
    assert (elsewhere / "run" / "summary.json").is_file()
    cli = subprocess.run([python, "-m", "elsllm_rl.training", "agnet=ppo"], cwd=elsewhere, capture_output=True,
                         text=True, timeout=300)
    assert cli.returncode == 2 and "unknown config key 'agnet'" in cli.stderr
