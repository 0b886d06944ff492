"""A part of the grid: the agents, tasks and seeds ``recipes/reproduce.py`` starts."""
from __future__ import annotations

import json

import pytest

from elsllm_rl.experiments import reproduce, specs
from elsllm_rl.experiments.selection import Selection
from tests.scripts import run_script


def test_a_selection_parses_lists_and_ranges_and_keeps_only_its_cells():
    sel = Selection.parse(agents="elsllm, lstm_ppo", tasks="procgen:maze,RandomMaze", seeds="0,3-5,4")
    assert sel.agents == ("elsllm", "lstm_ppo") and sel.seeds == (0, 3, 4, 5)
    assert sel.tasks == ("procgen-maze", "RandomMaze")  # the env id or its run directory's spelling
    assert sel.keeps("elsllm", "procgen:maze", 3) and sel.keeps("lstm_ppo", "procgen-maze", 5)
    assert not sel.keeps("ppo", "RandomMaze", 3) and not sel.keeps("elsllm", "DoorKey-6x6", 3)
    assert not sel.keeps("elsllm", "RandomMaze", 2)
    assert not Selection.parse() and Selection.parse().keeps("ppo", "Unlock", 9) and str(Selection()) == "every cell"
    for bad, message in (("x", "whole numbers or ranges"), ("5-3", "from a seed of 0 or more up"),
                         ("-1", "whole numbers or ranges")):
        with pytest.raises(ValueError, match=message):
            Selection.parse(seeds=bad)


def test_the_jobs_of_a_selection_are_its_cells_runs_still_to_do(tmp_path):
    done = tmp_path / "out" / "fig5" / "elsllm_RandomMaze_s3"
    done.mkdir(parents=True)
    frames = specs.EXPERIMENTS["fig5"].frames_for("RandomMaze", "cpu")
    (done / "summary.json").write_text(json.dumps({"frames": frames}))
    sel = Selection.parse(agents="elsllm,lstm_ppo", tasks="RandomMaze", seeds="3-4")
    jobs = reproduce.experiment_jobs("cpu", ["fig5"], tmp_path / "runs", tmp_path / "out", 2, selection=sel)
    assert sorted(job.run.path.name for job in jobs) == ["elsllm_RandomMaze_s4", "lstm_ppo_RandomMaze_s3",
                                                         "lstm_ppo_RandomMaze_s4"]
    assert f"total_frames={frames}" in jobs[0].overrides  # the planned run: a selection changes which, not what
    # a seed beyond the plan's is no run of it: nothing to start
    assert reproduce.experiment_jobs("cpu", ["fig5"], tmp_path / "runs", tmp_path / "out", 2,
                                     selection=Selection.parse(seeds="9")) == []
    with pytest.raises(ValueError, match="no experiment of fig5 at the cpu budget runs the agent\\(s\\) dtqn; "
                       "they run: elsllm, lstm_ppo, ppo"):
        reproduce.experiment_jobs("cpu", ["fig5"], tmp_path / "runs", tmp_path / "out", 2,
                                  selection=Selection.parse(agents="dtqn"))
    with pytest.raises(ValueError, match="runs the task\\(s\\) DoorKey-6x6"):
        Selection.parse(tasks="DoorKey-6x6").check("cpu", ["fig5", "fig8"])
    Selection.parse(agents="helm", tasks="DoorKey-6x6").check("cpu", ["table1"])  # a table reads its figure's runs


def test_the_dry_run_lists_the_selected_runs_and_names_a_bad_selection(tmp_path):
    ran = run_script("recipes/reproduce.py", "--budget", "cpu", "--only", "fig5", "--agents", "elsllm",
                     "--seeds", "4", "--dry-run", "--root", str(tmp_path / "runs"), "--out", str(tmp_path / "out"))
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert "the selection (--agents elsllm --seeds 4) starts 1 run(s):" in ran.stdout
    assert f"start {tmp_path / 'runs' / 'fig5' / 'elsllm_RandomMaze_s4'}" in ran.stdout
    bad = run_script("recipes/reproduce.py", "--budget", "cpu", "--only", "fig5", "--tasks", "Unlock", "--dry-run")
    assert bad.returncode == 2 and "runs the task(s) Unlock; they run: RandomMaze" in bad.stderr
