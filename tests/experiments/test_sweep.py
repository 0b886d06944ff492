"""The tuning sweep: its jobs, the rule that picks each agent's choice, and writing it into tuned.yaml."""
from __future__ import annotations

import json
import shutil

import pytest
import yaml

from elsllm_rl.experiments.jobs import run_jobs
from elsllm_rl.experiments.sweep import load_grid, report_sweep, sweep_jobs
from elsllm_rl.run import config_dir, load_config
from tests.experiments.test_study import TINY


def test_sweep_runs_every_configuration_and_picks_the_best_auc(tmp_path):
    grid = {
        "tasks": {"DoorKey-5x5": 64}, "seeds": [0], "overrides": TINY,
        "grids": {"ppo": {"a": {"lr": 1.0e-4}, "b": {"lr": 3.0e-4}}, "helm": {"a": {}, "b": {"helm_beta": 1.0}}},
    }
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(grid))
    root, out = tmp_path / "sweep", tmp_path / "out"
    jobs = sweep_jobs(["ppo"], root, out, path, parallel=1)
    assert run_jobs(jobs, 1, tag="sweep", in_process=True) == 0 and len(jobs) == 2
    assert json.loads((root / "ppo" / "b" / "DoorKey-5x5_s0" / "config.json").read_text())["lr"] == 3.0e-4
    assert sweep_jobs(["ppo"], root, out, path) == []
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text(yaml.safe_dump({"elsllm_train_input": {"same_as": "elsllm"}}))
    chosen = report_sweep(root, out, path, apply=tuned)
    rows = (out / "sweep.csv").read_text().splitlines()[1:]
    aucs = {r.split(",")[1]: float(r.split(",")[5]) for r in rows}
    assert chosen["ppo"]["configuration"] == max(aucs, key=aucs.get)
    assert yaml.safe_load((out / "chosen.yaml").read_text()) == chosen
    assert "helm" not in chosen  # never ran: no choice
    written = yaml.safe_load(tuned.read_text())
    assert written["ppo"] == {"minigrid": chosen["ppo"]} and written["elsllm_train_input"] == {"same_as": "elsllm"}
    # the file is what settings=tuned reads
    (tmp_path / "configs").mkdir()
    for name in ("train.yaml", "tasks.yaml"):
        shutil.copy(config_dir() / name, tmp_path / "configs" / name)
    shutil.copy(tuned, tmp_path / "configs" / "tuned.yaml")
    cfg = load_config(["agent=ppo", "env=Unlock", "settings=tuned"], config_dir=tmp_path / "configs")
    assert cfg["lr"] == chosen["ppo"]["settings"]["lr"]
    readme = (out / "README.md").read_text()
    assert "**chosen**" in readme and "CPU-hours" in readme
    assert (out / "sweep.png").is_file()
    # a later session (a fresh clone: no run directories) finds the committed runs and skips them
    shutil.rmtree(root)
    assert sweep_jobs(["ppo"], root, out, path) == []
    assert report_sweep(root, out, path) == chosen
    uneven = dict(grid, grids={"ppo": {"a": {}}, "helm": {"a": {}, "b": {}}})
    path.write_text(yaml.safe_dump(uneven))
    with pytest.raises(ValueError, match="as many configurations"):
        sweep_jobs(["ppo"], root, out, path)


def test_the_shipped_sweep_loads_and_every_ppo_agent_tries_the_same_grid_size():
    grid = load_grid()
    sizes = {agent: len(configs) for agent, configs in grid["grids"].items() if agent != "dtqn"}
    assert len(set(sizes.values())) == 1


def test_the_rule_keeps_the_incumbent_unless_the_best_beats_it_beyond_the_seed_noise():
    from elsllm_rl.experiments.sweep import choose

    noisy = {"a": {"t1": [0.4, 0.6], "t2": [0.3, 0.5]}, "b": {"t1": [0.45, 0.65], "t2": [0.35, 0.55]}}
    kept = choose(noisy, incumbent="a")
    assert (kept.best, kept.configuration, kept.changed) == ("b", "a", False)
    assert kept.seed_sd == pytest.approx(0.1414, abs=1e-4) and kept.margin == pytest.approx(0.2, abs=1e-4)
    clear = {"a": {"t1": [0.40, 0.42], "t2": [0.30, 0.32]}, "b": {"t1": [0.80, 0.82], "t2": [0.70, 0.72]}}
    adopted = choose(clear, incumbent="a")
    assert (adopted.configuration, adopted.changed) == ("b", True) and adopted.difference == pytest.approx(0.4)
    assert choose(noisy).configuration == "b"  # no incumbent: the best
