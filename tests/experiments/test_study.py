"""A study: the grid's jobs, what is skipped, and its report."""
from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import pytest

from elsllm_rl.experiments.study import grid_jobs, report_study

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = [
    "env_options={obs_mode: symbolic}", "lm=tiny", "window=16", "num_envs=2", "rollout_len=16",
    "minibatches=2", "epochs=1", "features=16", "lstm_hidden=16",
]


@pytest.mark.long
def test_study_runs_two_at_a_time_skips_done_runs_and_reports(tmp_path):
    """The recipe as a user runs it: two runs at once, one thread each, then skipped."""
    args = [sys.executable, "recipes/study.py", "run", "--envs", "DoorKey-5x5", "--agents", "ppo", "--seeds", "0", "1",
            "--total-frames", "64", "--root", str(tmp_path / "runs"), "--jobs", "2", "--", *TINY]
    res = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert res.stdout.count("finished: ") == 2
    for seed in (0, 1):
        run_dir = tmp_path / "runs" / f"ppo_DoorKey-5x5_s{seed}"
        assert json.loads((run_dir / "config.json").read_text())["threads"] == 1
        assert "run directory:" in (run_dir / "study.log").read_text()
    assert grid_jobs(["DoorKey-5x5"], ["ppo"], [0, 1], 64, tmp_path / "runs", TINY) == []
    out = tmp_path / "results"
    report_study(tmp_path / "runs", out)
    table = (out / "README.md").read_text()
    assert "| DoorKey-5x5 | ppo | 2 | 64 |" in table
    assert "never (0/2) |" in table  # 64 frames reach no return of 0.8
    assert (out / "curves_DoorKey-5x5.png").is_file()
    assert json.loads((out / "ppo_DoorKey-5x5_s1" / "summary.json").read_text())["seed"] == 1


def _fake_run(root: pathlib.Path, agent: str, env: str, seed: int, final: float) -> None:
    """A run directory as training leaves it (metrics rising to ``final``)."""
    d = root / f"{agent}_{env.replace(':', '-')}_s{seed}"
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
    table = report_study(root, out).read_text()
    assert "| Unlock | elsllm | 3 | 20480 | 0.910 ± 0.010 | 0.910 [0.900, 0.920] |" in table
    assert "| elsllm | 2 | 6 | 0.910 |" in table  # the IQM over both tasks' six runs
    assert "| ppo | 1.00 | [1.00, 1.00] |" in table  # every ELSLLM run beats every PPO run
    # 12 runs of 9 x 3 s and one paused iteration counted at 5 x 3 s: 504 s (3.1 h with the pauses)
    assert "CPU time of these runs" in table and "total 0.1 CPU-hours" in table
    assert "12 runs at all of their machine's cores (`threads: null`)" in table  # no thread count recorded
    assert (out / "figure.png").is_file()
    summary = json.loads((root / "ppo_Unlock_s2" / "summary.json").read_text())  # a run at twice the budget
    (root / "ppo_Unlock_s2" / "summary.json").write_text(json.dumps({**summary, "frames": 40960}))
    assert "| Unlock | ppo | 3 | mixed: 2 at 20480, 1 at 40960 |" in report_study(root, out).read_text()


def test_report_lists_each_seed_and_marks_rising_and_plateaued_cells(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_grid(root, ("Unlock",))  # curves rising linearly to the end
    for seed, final in ((1, 0.0), (0, 0.95)):  # a cell split between solving and failing, flat at the end
        _fake_run(root, "helm", "Unlock", seed, final)
        path = root / f"helm_Unlock_s{seed}" / "metrics.csv"
        rows = path.read_text().splitlines()
        path.write_text("\n".join(rows[:1] + [",".join([r.split(",")[0], r.split(",")[1], str(final), "20",
                                                        str(final), "4", "1", "2"]) for r in rows[1:]]) + "\n")
    table = report_study(root, out).read_text()
    assert "| Unlock | elsllm | 3 | 0: 0.900, 1: 0.910, 2: 0.920 | +0.182 | +0.184 (2) | rising |" in table
    assert "| Unlock | helm | 2 | 0: 0.950, 1: 0.000 | +0.000 | +0.000 (0) | plateaued |" in table
    path = root / "helm_Unlock_s1" / "metrics.csv"  # seed 1 solved, then collapsed in its last 20% of frames
    rows = path.read_text().splitlines()
    path.write_text("\n".join(rows[:1] + [",".join([r.split(",")[0], r.split(",")[1], ret, "20", ret, "4", "1", "2"])
                                          for r, ret in zip(rows[1:], ["0.9"] * (len(rows) - 2) + ["0.0"])]) + "\n")
    table = report_study(root, out).read_text()
    assert "| Unlock | helm | 2 | 0: 0.950, 1: 0.000 |" in table and "(1) | falling |" in table


def test_one_seed_s_climb_is_read_against_the_task_s_success_threshold(tmp_path):
    root = tmp_path / "runs"
    for seed in range(3):  # seed 0 climbs to 4.0 (late rise +0.8), seeds 1 and 2 flat at 4.0
        _fake_run(root, "ppo", "procgen:maze", seed, 4.0)
        if seed:
            path = root / f"ppo_procgen-maze_s{seed}" / "metrics.csv"
            rows = path.read_text().splitlines()
            path.write_text("\n".join(rows[:1] + [",".join([*r.split(",")[:2], "4.0", "20", "4.0", "4", "1", "2"])
                                                  for r in rows[1:]]) + "\n")
    row = "| procgen:maze | ppo | 3 | 0: 4.000, 1: 4.000, 2: 4.000 | +0.267 | +0.800 (0) |"
    # within twice the seeds' standard error of zero; one seed's +0.8 is a quarter of the
    # threshold's 5 (Procgen's) or less, but far above a quarter of MiniGrid's 0.8
    assert f"{row} plateaued |" in report_study(root, tmp_path / "a", threshold=5.0).read_text()
    assert f"{row} rising |" in report_study(root, tmp_path / "b", threshold=0.8).read_text()


def test_report_aggregates_over_the_tasks_every_agent_has_run(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_grid(root, ("DoorKey-5x5", "DoorKey-6x6"))
    _fake_run(root, "ppo", "Unlock", 0, 1.0)  # a task under way: only PPO has a run there
    table = report_study(root, out).read_text()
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
    table = report_study(root, out, floor=floor).read_text()
    assert "uniform-random policy's mean return (random_policy.json): procgen:maze 2.500 over 4 episodes." in table
    assert "caveflyer" not in table and (out / "figure.png").is_file()
    floor.write_text(json.dumps({"procgen:maze": {"episodes": 4}}))  # no returns
    with pytest.raises(ValueError, match=f"--floor {floor}: expected .*KeyError"):
        report_study(root, out, floor=floor)
    with pytest.raises(FileNotFoundError, match="no such file"):
        report_study(root, out, floor=tmp_path / "x")


def test_report_keeps_the_committed_runs_of_earlier_sessions_and_study_skips_them(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_run(root, "elsllm", "Unlock", 0, 0.9)
    report_study(root, out)
    # a later session: the run directories are gone, a new run is finished
    shutil.rmtree(root)
    _fake_run(root, "elsllm", "Unlock", 1, 0.8)
    table = report_study(root, out).read_text()
    assert "| Unlock | elsllm | 2 | 20480 | 0.850 ± 0.071 |" in table  # both sessions' seeds
    assert "| elsllm |  | {} | 16 | 128 |  |  | 0.0007 |" in table  # the agent's configuration row
    # the grid counts the committed seed 0 as done (its config.json is what these overrides make) and runs seed 2
    from elsllm_rl.run import load_config

    same = ["num_envs=16", "rollout_len=128", "lr=7e-4"]
    config = load_config(["agent=elsllm", "env=Unlock", "seed=0", "total_frames=20480", *same])
    (out / "elsllm_Unlock_s0" / "config.json").write_text(json.dumps(config))
    todo = grid_jobs(["Unlock"], ["elsllm"], [0, 2], 20480, tmp_path / "new", same, results=out)
    assert [job.run.path.name for job in todo] == ["elsllm_Unlock_s2"]
    assert todo[0].command()[-3:] == ["lr=7e-4", f"run_dir={tmp_path / 'new' / 'elsllm_Unlock_s2'}", "progress=false"]


def test_a_run_resumed_to_more_frames_keeps_its_committed_finish_until_it_finishes_again(tmp_path):
    root, out = tmp_path / "runs", tmp_path / "out"
    _fake_run(root, "ppo", "FourRooms", 4, 0.5)
    run = root / "ppo_FourRooms_s4"
    (run / "config.json").write_text(json.dumps({"num_envs": 16, "rollout_len": 128, "env_options": {},
                                                 "total_frames": 20480}))
    report_study(root, out)
    committed = {name: (out / run.name / name).read_text() for name in ("metrics.csv", "config.json")}
    # resumed to twice the frames and under way: its config and metrics are the new run's, its summary the old
    (run / "config.json").write_text(json.dumps({"num_envs": 16, "rollout_len": 128, "env_options": {},
                                                 "total_frames": 40960}))
    with (run / "metrics.csv").open("a") as f:
        f.write("11,22528,0.9,20,0.9,4,1,2\n")
    table = report_study(root, out).read_text()
    assert {name: (out / run.name / name).read_text() for name in committed} == committed
    assert "| FourRooms | ppo | 1 | 20480 | 0.500 |" in table
    # finished again: the new finish replaces the committed one
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, "frames": 40960, "final_return": 0.9}))
    table = report_study(root, out).read_text()
    assert json.loads((out / run.name / "config.json").read_text())["total_frames"] == 40960
    assert "| FourRooms | ppo | 1 | 40960 | 0.900 |" in table


def test_a_run_trained_with_other_settings_is_stale_and_runs_again_kept_aside(tmp_path):
    from elsllm_rl.run import load_config

    overrides = ["env_options={obs_mode: symbolic}", "lr=1e-3"]
    root, out = tmp_path / "runs", tmp_path / "out"
    today = load_config(["agent=ppo", "env=Unlock", "seed=0", "total_frames=64", *overrides])
    for base, lr in ((out, 1e-3), (root, 5e-4)):  # the committed copy matches; the local run does not
        run = base / "ppo_Unlock_s0"
        run.mkdir(parents=True)
        (run / "summary.json").write_text(json.dumps({"frames": 64}))
        (run / "config.json").write_text(json.dumps({**today, "lr": lr}))
    assert grid_jobs(["Unlock"], ["ppo"], [0], 64, root, overrides, results=out) == []  # committed and current
    (out / "ppo_Unlock_s0" / "config.json").write_text(json.dumps({**today, "lr": 2e-3}))
    todo = grid_jobs(["Unlock"], ["ppo"], [0], 64, root, overrides, results=out)
    assert [job.run.path.name for job in todo] == ["ppo_Unlock_s0"]  # both stale: it runs again
    assert (root / "ppo_Unlock_s0.stale" / "config.json").is_file() and not (root / "ppo_Unlock_s0").exists()
    assert todo[0].command()[-2] == f"run_dir={root / 'ppo_Unlock_s0'}"  # a new run, not a resume
