"""A run's configuration: shipped with the package, per task family, and a resume that reads its own."""
from __future__ import annotations

import json
import shutil

import pytest
import yaml

from elsllm_rl.run import ConfigMismatchError, check_overrides, config_dir, default_config, load_config
from elsllm_rl.run.config import normalise_legacy, read_yaml, tuned_settings
from elsllm_rl.training import train

TINY = ["env=DoorKey-5x5", "env_options={obs_mode: symbolic}", "num_envs=2", "rollout_len=16", "minibatches=2",
        "epochs=1", "features=16", "progress=false", "total_frames=32"]


def test_a_tuned_run_resumes_after_tuned_yaml_changes(tmp_path):
    configs = tmp_path / "configs"
    shutil.copytree(config_dir(), configs)
    run = tmp_path / "run"
    cfg = load_config(["agent=ppo", "settings=tuned", f"run_dir={run}", *TINY], config_dir=configs)
    train(cfg)
    # the sweep picks another lr for PPO afterwards: a new run takes it, the old one resumes as it was
    tuned = yaml.safe_load((configs / "tuned.yaml").read_text())
    tuned["ppo"]["minigrid"]["settings"]["lr"] = 1.5e-3
    (configs / "tuned.yaml").write_text(yaml.safe_dump(tuned))
    assert load_config(["agent=ppo", "settings=tuned", *TINY], config_dir=configs)["lr"] == 1.5e-3
    resumed = load_config([f"resume={run}", "total_frames=64"], config_dir=configs)
    assert resumed["lr"] == cfg["lr"] != 1.5e-3 and resumed["total_frames"] == 64
    assert train(resumed)["frames"] == 64
    # only the run-only keys may change on a resume; a repeated value is no change
    assert load_config([f"resume={run}", "agent=ppo", f"lr={cfg['lr']}"], config_dir=configs)["lr"] == cfg["lr"]
    with pytest.raises(ConfigMismatchError, match="only the run-only keys .* may change .*lr: the run has"):
        load_config([f"resume={run}", "lr=0.1"], config_dir=configs)
    with pytest.raises(FileNotFoundError, match="no config.json there"):
        load_config([f"resume={tmp_path / 'nothing'}"])


def test_tuned_settings_are_keyed_by_agent_and_task_family():
    minigrid = tuned_settings("ppo", "DoorKey-5x5")
    assert tuned_settings("ppo", "procgen:maze") == minigrid  # said in the file: same_as minigrid, untuned there
    assert tuned_settings("elsllm_train_llm", "Unlock") == tuned_settings("elsllm", "Unlock")


def test_legacy_values_of_committed_runs_read_under_their_new_names(tmp_path):
    assert normalise_legacy({"settings": "helm", "jlp_scale": "seed"}) == {"settings": "per_task",
                                                                          "jlp_scale": "paper"}
    run = tmp_path / "old"
    run.mkdir()
    saved = {**load_config(["agent=ppo", *TINY]), "settings": "helm", "jlp_scale": "seed"}
    (run / "config.json").write_text(json.dumps(saved))
    cfg = load_config([f"resume={run}"])
    assert (cfg["settings"], cfg["jlp_scale"]) == ("per_task", "paper")


def test_a_tuned_agent_takes_no_per_task_value_the_sweep_did_not_try():
    per_task = load_config(["agent=ppo", "env=RedBlueDoors-6x6"])
    tuned = load_config(["agent=ppo", "env=RedBlueDoors-6x6", "settings=tuned"])
    assert per_task["ent_coef_final"] == 0.0  # HELM's entropy decay on RedBlueDoors
    assert tuned["ent_coef_final"] is None and tuned["lr"] == tuned_settings("ppo", "RedBlueDoors-6x6")["lr"]
    dtqn = load_config(["agent=dtqn", "env=DoorKey-5x5", "settings=tuned"])
    assert dtqn["rollout_len"] == default_config()["rollout_len"] != 32  # not HELM's DoorKey-5x5 rollout
    procgen = load_config(["agent=ppo", "env=procgen:maze", "settings=tuned"])
    assert procgen["total_frames"] == 25_000_000  # the budgets stay


def test_the_minibatch_rule_is_ppo_s_alone():
    """PPO's minibatches split a batch of num_envs*rollout_len frames; DTQN samples replay
    slices, so one env stepping one frame at a time (its reference rhythm) is a valid DTQN run."""
    one_step = ["env=DoorKey-5x5", "num_envs=1", "rollout_len=1", "minibatches=8"]
    with pytest.raises(ValueError, match="must be a multiple of minibatches=8"):
        load_config(["agent=ppo", *one_step])
    assert load_config(["agent=dtqn", *one_step])["rollout_len"] == 1


def test_read_yaml_gives_a_fresh_copy_and_sees_an_edited_file(tmp_path):
    (tmp_path / "a.yaml").write_text("lr: 0.001\nenv_options: {obs_mode: symbolic}\n")
    first = read_yaml("a.yaml", tmp_path)
    first["env_options"]["obs_mode"] = "rgb"  # a caller's change does not reach the next reader
    assert read_yaml("a.yaml", tmp_path) == {"lr": 0.001, "env_options": {"obs_mode": "symbolic"}}
    (tmp_path / "a.yaml").write_text("lr: 0.0025\n")
    assert read_yaml("a.yaml", tmp_path) == {"lr": 0.0025}
    assert read_yaml("missing.yaml", tmp_path) == {} and read_yaml("a.yaml", tmp_path / "nowhere") == {}


def test_overrides_are_checked_before_anything_runs():
    assert check_overrides(["threads=1", "seed=3"]) == {"threads": 1, "seed": 3}
    with pytest.raises(ValueError, match="'fig6rgb' is not key=value"):
        check_overrides(["fig6rgb"])
    with pytest.raises(ValueError, match="unknown config key 'tread'"):
        check_overrides(["tread=1"])
