from __future__ import annotations

import json
import pathlib
import shutil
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
    from elsllm_rl.run.curves import _label

    assert _label(tmp_path / "r", "collector") == "PPO DoorKey-5x5 collector=local"


def test_sweep_runs_every_configuration_and_picks_the_best_auc(tmp_path):
    import yaml

    grid = {
        "tasks": {"DoorKey-5x5": 64}, "seeds": [0], "overrides": TINY,
        "grids": {"ppo": {"a": {"lr": 1.0e-4}, "b": {"lr": 3.0e-4}}, "helm": {"a": {}, "b": {"helm_beta": 1.0}}},
    }
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(grid))
    root, out = tmp_path / "sweep", tmp_path / "out"
    res = _py("recipes/study.py", "sweep", "run", "--grid", str(path), "--agents", "ppo", "--root", str(root),
              "--jobs", "2", "--results", str(out))
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert res.stdout.count("finished: ") == 2
    assert json.loads((root / "ppo" / "b" / "DoorKey-5x5_s0" / "config.json").read_text())["lr"] == 3.0e-4
    again = _py("recipes/study.py", "sweep", "run", "--grid", str(path), "--agents", "ppo", "--root", str(root),
                "--results", str(out))
    assert "[sweep] 0 runs to do" in again.stdout
    tuned = tmp_path / "tuned.yaml"
    rep = _py("recipes/study.py", "sweep", "report", "--grid", str(path), "--root", str(root), "--out", str(out),
              "--apply", str(tuned))
    assert rep.returncode == 0, rep.stderr[-2000:]
    rows = (out / "sweep.csv").read_text().splitlines()[1:]
    aucs = {r.split(",")[1]: float(r.split(",")[5]) for r in rows}
    chosen = yaml.safe_load((out / "chosen.yaml").read_text())
    assert chosen["ppo"]["configuration"] == max(aucs, key=aucs.get)
    assert "helm" not in chosen  # never ran: no choice
    assert yaml.safe_load(tuned.read_text()) == chosen
    readme = (out / "README.md").read_text()
    assert "**chosen**" in readme and "CPU-hours" in readme
    assert (out / "sweep.png").is_file()
    # a later session (a fresh clone: no run directories) finds the committed runs and skips them
    shutil.rmtree(root)
    fresh = _py("recipes/study.py", "sweep", "run", "--grid", str(path), "--agents", "ppo", "--root", str(root),
                "--results", str(out))
    assert "[sweep] 0 runs to do" in fresh.stdout
    rep2 = _py("recipes/study.py", "sweep", "report", "--grid", str(path), "--root", str(root), "--out", str(out))
    assert rep2.returncode == 0 and yaml.safe_load((out / "chosen.yaml").read_text()) == chosen
    uneven = dict(grid, grids={"ppo": {"a": {}}, "helm": {"a": {}, "b": {}}})
    path.write_text(yaml.safe_dump(uneven))
    bad = _py("recipes/study.py", "sweep", "run", "--grid", str(path), "--root", str(root))
    assert bad.returncode != 0 and "as many configurations" in bad.stderr


def _fake_run(root: pathlib.Path, agent: str, env: str, seed: int, final: float) -> None:
    """A run directory as train.py leaves it (metrics rising to ``final``)."""
    d = root / f"{agent}_{env}_s{seed}"
    d.mkdir(parents=True)
    rows = ["iteration,frames,episode_return,episode_length,success_rate,episodes,time_collect,time_update"]
    # 3 s an iteration; the fifth was paused for 15 minutes
    rows += [f"{i},{i * 2048},{final * i / 10:.4f},20,{final * i / 10:.4f},4,{900 if i == 5 else 1},2"
             for i in range(1, 11)]
    (d / "metrics.csv").write_text("\n".join(rows) + "\n")
    (d / "summary.json").write_text(json.dumps({
        "agent": agent, "env": env, "seed": seed, "frames": 20480, "final_return": final,
        "final_episode_length": 20.0, "final_success_rate": final, "final_window": 20480}))
    (d / "config.json").write_text(json.dumps({"num_envs": 16, "rollout_len": 128, "env_options": {}, "lr": 7e-4}))


def _fake_grid(root: pathlib.Path, envs: tuple[str, ...]) -> None:
    """Three seeds of ELSLLM (final 0.90-0.92) and PPO (0.50-0.52) on each of ``envs``."""
    for env in envs:
        for seed in range(3):
            _fake_run(root, "elsllm", env, seed, 0.9 + 0.01 * seed)
            _fake_run(root, "ppo", env, seed, 0.5 + 0.01 * seed)


def test_report_writes_confidence_intervals_the_iqm_and_the_probability_of_improvement(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_grid(root, ("DoorKey-5x5", "Unlock"))
    res = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    table = (out / "README.md").read_text()
    assert "| Unlock | elsllm | 3 | 20480 | 0.910 ± 0.010 | 0.910 [0.900, 0.920] |" in table
    assert "| elsllm | 2 | 6 | 0.910 |" in table  # the IQM over both tasks' six runs
    assert "| ppo | 1.00 | [1.00, 1.00] |" in table  # every ELSLLM run beats every PPO run
    # 12 runs of 9 x 3 s and one paused iteration counted at 5 x 3 s: 504 s (3.1 h with the pauses)
    assert "CPU time of these runs" in table and "total 0.1 CPU-hours" in table
    assert (out / "figure.png").is_file()


def test_report_aggregates_over_the_tasks_every_agent_has_run(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_grid(root, ("DoorKey-5x5", "DoorKey-6x6"))
    _fake_run(root, "ppo", "Unlock", 0, 1.0)  # a task under way: only PPO has a run there
    res = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    table = (out / "README.md").read_text()
    assert "over the 2 tasks every agent has run; left out, not yet run by every agent: Unlock" in table
    assert "| elsllm | 2 | 6 | 0.910 |" in table and "| ppo | 2 | 6 | 0.510 |" in table
    assert "| ppo | 1.00 | [1.00, 1.00] |" in table


def test_report_states_and_draws_the_random_floor_of_the_tasks_it_has_runs_of(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_grid(root, ("procgen:maze",))
    floor = tmp_path / "random_policy.json"
    # caveflyer has no runs: its floor is left out of the table and the figure
    floor.write_text(json.dumps({"procgen:maze": {"episodes": 4, "returns": [0.0, 10.0, 0.0, 0.0]},
                                 "procgen:caveflyer": {"episodes": 2, "returns": [0.0, 1.0]}}))
    res = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out), "--floor", str(floor))
    assert res.returncode == 0, res.stderr[-2000:]
    table = (out / "README.md").read_text()
    assert "uniform-random policy's mean return (random_policy.json): procgen:maze 2.500 over 4 episodes." in table
    assert "caveflyer" not in table and (out / "figure.png").is_file()
    floor.write_text(json.dumps({"procgen:maze": {"episodes": 4}}))  # no returns
    bad = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out), "--floor", str(floor))
    assert bad.returncode != 0 and f"--floor {floor}: expected" in bad.stderr and "KeyError" in bad.stderr
    gone = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out), "--floor", str(tmp_path / "x"))
    assert gone.returncode != 0 and "no such file" in gone.stderr


def test_report_keeps_the_committed_runs_of_earlier_sessions_and_study_skips_them(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_run(root, "elsllm", "Unlock", 0, 0.9)
    assert _py("recipes/study.py", "report", "--root", str(root), "--out", str(out)).returncode == 0
    # a later session: the run directories are gone, a new run is finished
    shutil.rmtree(root)
    _fake_run(root, "elsllm", "Unlock", 1, 0.8)
    res = _py("recipes/study.py", "report", "--root", str(root), "--out", str(out))
    assert res.returncode == 0, res.stderr[-2000:]
    table = (out / "README.md").read_text()
    assert "| Unlock | elsllm | 2 | 20480 | 0.850 ± 0.071 |" in table  # both sessions' seeds
    assert "| elsllm |  | {} | 16 | 128 |  |  | 0.0007 |" in table  # the agent's configuration row
    # the study runner counts the committed seed 0 as done and runs only seed 2
    args = ["recipes/study.py", "run", "--envs", "Unlock", "--agents", "elsllm", "--seeds", "0", "2",
            "--total-frames", "20480", "--root", str(tmp_path / "new"), "--results", str(out), "--", "nokey=1"]
    again = _py(*args)
    assert "done already" in again.stdout and "elsllm_Unlock_s0" in again.stdout
    assert "FAILED" in again.stdout and "elsllm_Unlock_s2" in again.stdout  # it tried seed 2 (bad key: fails fast)


def test_the_pool_prints_whole_lines_when_runs_go_two_at_a_time(tmp_path, capfd):
    import importlib.util

    spec = importlib.util.spec_from_file_location("study_recipe", ROOT / "recipes" / "study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    todo = [(tmp_path / f"run{i}", [sys.executable, "-c", "pass"]) for i in range(8)]
    assert study.run_commands(todo, jobs=2, tag="pool") == 0
    lines = capfd.readouterr().out.splitlines()
    assert len(lines) == 16 and all(line.startswith("[pool] ") and line.count("[pool]") == 1 for line in lines)
    assert sorted(line for line in lines if "finished" in line) == sorted(f"[pool] finished: {d}" for d, _ in todo)
