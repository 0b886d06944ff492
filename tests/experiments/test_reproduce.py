"""The paper's experiments: the plan, the verdict rules, the report and the smoke budget end to end (CI)."""
from __future__ import annotations

import json
import pathlib
import sys

import pytest

from elsllm_rl.experiments import claims, plan, report, reproduce, specs
from elsllm_rl.experiments.jobs import Job
from elsllm_rl.experiments.plan import plan_table
from elsllm_rl.run import RunDir
from tests.scripts import run_script

ROOT = pathlib.Path(__file__).resolve().parents[2]


def print_plan(*args, **kwargs):
    lines, left = plan_table(*args, **kwargs)
    print("\n".join(lines))
    return left


def test_compare_says_ahead_behind_level_and_why_not():
    compare = claims.compare
    hi, lo = [0.9, 0.92, 0.91, 0.93, 0.9], [0.1, 0.12, 0.11, 0.1, 0.13]
    assert compare(hi, lo).verdict == "ahead" and compare(lo, hi).verdict == "behind"
    assert compare([0.1, 0.9, 0.5, 0.4, 0.6], [0.2, 0.8, 0.5, 0.5, 0.5]).verdict == "level"
    # a difference the test resolves but below the practical margin: ceiling runs that differ by a step
    top, next_ = [0.963, 0.962, 0.964, 0.963, 0.962], [0.955, 0.956, 0.954, 0.955, 0.956]
    assert compare(top, next_).verdict == "level"
    assert compare(top, next_, margin=0.001).verdict == "ahead"
    # three seeds are an anecdote: the rule is at least five (3 against 3 never reaches p 0.05)
    assert compare(hi[:3], lo[:3]).verdict == "too few seeds"
    assert compare([float("nan")], [0.4]).verdict == "no episode ended"


def test_table1_sets_dtqn_beside_the_papers_numbers_and_needs_the_three_long_tasks():
    assert claims.against_paper(0.5, 0.4, 0.6, 0.94) == "below (worse)"
    assert claims.against_paper(0.01, 0.005, 0.02, 0.0207, lower_is_better=True) == "below (better)"
    assert claims.against_paper(0.3, 0.1, 0.5, 0.31) == "level"
    envs = specs.MINIGRID
    finals = {("DoorKey-5x5", "dtqn"): [0.95, 0.96, 0.97, 0.95, 0.97], ("Unlock", "dtqn"): [0.1, 0.2, 0.3, 0.2, 0.2]}
    _, _, verdict, rows = report._table1(finals, envs)
    assert verdict == "inconclusive at this budget (1 of 3 of those tasks run)"
    assert any(r.startswith("| DoorKey-5x5 | 0.960 [") and r.endswith("| 5 | 0.94 ± 0.00 | above (better) |")
               for r in rows)
    # three seeds are no verdict: shown, read as too few seeds, not counted as run
    few = {**finals, ("FourRooms", "dtqn"): [0.0] * 3}
    _, _, verdict, rows = report._table1(few, envs)
    assert verdict == "inconclusive at this budget (1 of 3 of those tasks run)"
    assert "| FourRooms | 0.000 [0.000, 0.000] | 3 | 0.09 ± 0.02 | too few seeds |" in rows
    finals.update({("FourRooms", "dtqn"): [0.0] * 5, ("RedBlueDoors-6x6", "dtqn"): [0.0] * 5})
    assert report._table1(finals, envs)[2] == "holds"
    finals[("FourRooms", "dtqn")] = [0.95] * 5
    assert report._table1(finals, envs)[2] == "does not hold"
    # a DTQN far below the paper's own on a task the paper's solved tests no claim about it
    finals[("DoorKey-5x5", "dtqn")] = [0.1] * 5
    assert report._table1(finals, envs)[2] == "not reproduced; claim not tested"


def test_plan_covers_every_experiment_and_the_dry_run_states_hours():
    runs = plan.plan("cpu", ["fig5", "fig6", "fig7", "fig8", "table1", "table2"])
    # 5 seeds a cell; Figure 6's 7 (28 comparisons), 10 for the four compared agents on its
    # four split tasks; Figure 7's 3 (inconclusive by budget alone)
    fig6 = 7 * 5 * 7 + 4 * 4 * (10 - 7)
    assert len(runs) == 3 * 5 + fig6 + 4 * 4 * 3 + 3 * 5
    frames = {(exp, env, agent): f for exp, env, agent, _, f in runs}
    # the tasks whose curves rose at 300k / 600k doubled (issue 46, item 4), DoorKey-5x5 kept
    assert frames[("fig6", "Unlock", "elsllm")] == 1_200_000 and frames[("fig6", "DoorKey-5x5", "ppo")] == 300_000
    assert frames[("fig6", "KeyCorridorS3R1", "helm")] == 600_000 and frames[("fig6", "FourRooms", "ppo")] == 4_096_000
    assert frames[("fig6", "Unlock", "dtqn")] == 600_000  # half at the cpu budget
    assert {f for (exp, *_), f in frames.items() if exp == "fig7"} == {50_000}
    paper = {(exp, env, agent): f for exp, env, agent, _, f in plan.plan("paper", ["fig6", "fig7"])}
    assert paper[("fig6", "FourRooms", "ppo")] == 2000 * 2048 and paper[("fig6", "DoorKey-6x6", "ppo")] == 1000 * 2048
    assert paper[("fig7", "procgen:miner", "elsllm")] == 25_000_000
    ran = run_script("recipes/reproduce.py", "--budget", "cpu", "--dry-run")
    assert ran.returncode == 0, ran.stderr[-2000:]
    out = ran.stdout
    assert "CPU-hours" in out and "total: 371 runs" in out  # the left: line counts the committed ones out
    assert " runs not finished" in out or "left: nothing" in out


def test_the_dry_run_counts_the_runs_finished_or_committed(tmp_path, capsys):
    for base, seed in ((tmp_path / "out", 0), (tmp_path / "runs", 1)):
        run = base / "fig6" / f"ppo_DoorKey-5x5_s{seed}"
        run.mkdir(parents=True)
        (run / "summary.json").write_text('{"frames": 300032}')
    short = tmp_path / "runs" / "fig6" / "ppo_DoorKey-5x5_s2"  # under way: not finished
    short.mkdir()
    (short / "summary.json").write_text('{"frames": 100000}')
    left = print_plan("cpu", ["fig6"], 2, tmp_path / "runs", tmp_path / "out")
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if "DoorKey-5x5" in line and " ppo " in line)
    assert row.split()[3:5] == ["7", "2"] and "left: 291 runs not finished" in out
    assert 0 < left < print_plan("cpu", ["fig6"], 2)
    # a run under way counts the frames it has left: it resumes from its checkpoint
    (short / "checkpoint.pt").write_bytes(b"")
    (short / "metrics.csv").write_text("iteration,frames\n1,100000\n")
    clock = plan.run_clock()
    saved = clock.seconds("ppo", "DoorKey-5x5", "symbolic", 100_000) / 3600
    assert print_plan("cpu", ["fig6"], 2, tmp_path / "runs", tmp_path / "out") == pytest.approx(left - saved, abs=1e-9)
    capsys.readouterr()
    for _, env, agent, seed, frames in plan.plan("cpu", ["fig8"]):  # every run finished: nothing left
        run = RunDir.named(tmp_path / "all" / "fig8", agent, env, seed).path
        run.mkdir(parents=True)
        (run / "summary.json").write_text(f'{{"frames": {frames}}}')
    assert print_plan("cpu", ["fig8"], 2, None, tmp_path / "all") == 0
    assert "left: nothing; every run of the plan is finished" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown experiment\\(s\\) fig9; accepted: fig5, fig6, fig6rgb, fig7, fig8, "
                       "pretraining, pretrainingrgb, table1, table2"):
        reproduce.resolve_only("fig6,fig9")


def test_the_dry_run_clocks_the_rgb_view_apart_from_the_symbolic_one(capsys, monkeypatch):
    assert plan.obs_mode_of(["lm=tiny", "env_options={obs_mode: rgb}"]) == "rgb"
    assert plan.obs_mode_of([]) is None
    assert plan.family("DoorKey-5x5") == "rgb"  # MiniGrid's default view
    assert plan.family("DoorKey-5x5", "symbolic") == "grid" != plan.family("RandomMaze")
    assert plan.family("procgen:maze", "rgb") == "procgen"
    # the same runs take longer on the RGB view (a CNN over 56x56 images) than on the symbolic one
    hours_rgb = print_plan("cpu", ["fig6rgb"], 2)
    rgb = specs.EXPERIMENTS["fig6rgb"]
    symbolic = specs.Experiment("fig6rgb", rgb.title, rgb.envs, rgb.agents, rgb.frames,
                                ["env_options={obs_mode: symbolic}"])
    monkeypatch.setitem(specs.EXPERIMENTS, "fig6rgb", symbolic)
    assert hours_rgb > print_plan("cpu", ["fig6rgb"], 2) > 0
    capsys.readouterr()


def test_the_dry_run_clocks_randommaze_by_its_own_runs_once_committed(capsys, monkeypatch):
    frames = specs.EXPERIMENTS["fig5"].frames_for("RandomMaze", "cpu")

    def ppo_hours():
        print_plan("cpu", ["fig5"], 2)
        row = next(line for line in capsys.readouterr().out.splitlines() if " ppo " in line)
        return float(row.split()[-1])

    monkeypatch.setattr(plan, "measured_fps", lambda results: {("ppo", "grid"): 1000.0})
    assert ppo_hours() == round(5 * frames / 1000 / 3600, 1)  # no RandomMaze run yet: the grid's clock
    monkeypatch.setattr(plan, "measured_fps", lambda results: {("ppo", "grid"): 1000.0, ("ppo", "randommaze"): 250.0})
    assert ppo_hours() == round(5 * frames / 250 / 3600, 1)
    # an agent with none of its own RandomMaze runs: its symbolic rate times the others' RandomMaze/symbolic ratio
    monkeypatch.setattr(plan, "measured_fps", lambda results: {("elsllm", "grid"): 1000.0, ("ppo", "grid"): 1000.0,
                                                            ("ppo", "randommaze"): 250.0})
    print_plan("cpu", ["fig5"], 2)
    row = next(line for line in capsys.readouterr().out.splitlines() if " elsllm " in line)
    assert float(row.split()[-1]) == round(5 * frames / 250 / 3600, 1)


def test_the_dry_run_clocks_an_agent_by_its_runs_at_the_grids_settings(tmp_path, monkeypatch):
    monkeypatch.setattr(plan, "tuned_agents", lambda: {"ppo", "elsllm_train_input"})

    def commit(name, agent, settings, fps, threads=1):
        run = tmp_path / "docs" / "results" / name
        run.mkdir(parents=True)
        cfg = {"agent": agent, "env": "Unlock", "env_options": {"obs_mode": "symbolic"}, "threads": threads}
        (run / "config.json").write_text(json.dumps(cfg if settings is None else {**cfg, "settings": settings}))
        (run / "metrics.csv").write_text("iteration,fps\n" + "".join(f"{i},{fps}\n" for i in range(6)))

    commit("old_a", "elsllm_train_input", None, 40.0)  # before settings= existed: HELM's
    commit("old_b", "elsllm_train_input", "helm", 50.0)
    commit("old_c", "dtqn", "helm", 70.0)
    # none at the grid's settings yet: every run counts
    assert plan.measured_fps(tmp_path / "docs" / "results")[("elsllm_train_input", "grid")] == 45.0
    commit("new", "elsllm_train_input", "tuned", 120.0)
    commit("ppo_helm", "ppo", "helm", 900.0)
    fps = plan.measured_fps(tmp_path / "docs" / "results")
    assert fps[("elsllm_train_input", "grid")] == 120.0  # only the run at the settings the grid gives it
    assert fps[("ppo", "grid")] == 900.0 and fps[("dtqn", "grid")] == 70.0  # otherwise every run counts
    commit("alone", "elsllm_train_input", "tuned", 170.0, threads=2)  # alone at two threads: faster per run
    commit("ppo_alone", "ppo", "helm", 1300.0, threads=None)
    fps = plan.measured_fps(tmp_path / "docs" / "results")
    assert fps[("elsllm_train_input", "grid")] == 120.0 and fps[("ppo", "grid")] == 900.0  # one thread's runs
    commit("ppo_tuned_alone", "ppo", "tuned", 1200.0, threads=2)
    assert plan.measured_fps(tmp_path / "docs" / "results")[("ppo", "grid")] == 1200.0  # the grid's settings first


def test_runs_go_task_by_task_through_one_pool_and_skip_committed_ones(tmp_path):
    committed = tmp_path / "out" / "fig6" / "ppo_DoorKey-5x5_s0"
    committed.mkdir(parents=True)
    (committed / "summary.json").write_text('{"frames": 300000}')
    todo = reproduce.experiment_jobs("cpu", ["table1"], tmp_path / "runs", tmp_path / "out", 2)
    names = [job.run.path.name for job in todo]
    assert len(names) == 7 * 5 * 7 + 4 * 4 * 3 - 1 and "ppo_DoorKey-5x5_s0" not in names
    tasks = [name.split("_")[-2] for name in names]
    assert tasks == sorted(tasks, key=specs.MINIGRID.index)  # one task's runs before the next task's
    cmd = todo[names.index("dtqn_DoorKey-5x5_s0")].command()
    assert cmd[:3] == [sys.executable, "-m", "elsllm_rl.training"]
    first = dict(arg.split("=", 1) for arg in cmd[3:])
    assert first["total_frames"] == "150000" and first["threads"] == "1" and "device" not in first
    assert first["run_dir"] == str(tmp_path / "runs" / "fig6" / "dtqn_DoorKey-5x5_s0")
    todo = reproduce.experiment_jobs("paper", ["fig8"], tmp_path / "runs", tmp_path / "out", 1, ["device=cpu"])
    for job in todo:  # the paper's budget takes a GPU where there is one; the user's word wins
        cmd = job.command()
        assert cmd.index("device=auto") < cmd.index("device=cpu")
        assert "settings=tuned" in cmd  # the ablations at ELSLLM's sweep choice (tuned.yaml same_as), as ELSLLM
    assert len(todo) == 3 * 5  # three agents, five seeds


def test_each_figure_title_states_its_budget_and_procgen_its_own_threshold(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(reproduce, "report_study", lambda *args, **kwargs: calls.append((args, kwargs)))
    monkeypatch.setattr(reproduce, "write_report", lambda *args, **kwargs: None)
    played = []  # the random policy's 96 episodes a task take two minutes: recorded here, not played
    monkeypatch.setattr(reproduce, "random_policy_returns", lambda *args: played.append(args))
    run = tmp_path / "runs" / "fig7" / "ppo_procgen-maze_s0"
    run.mkdir(parents=True)
    (run / "summary.json").write_text('{"frames": 50000}')
    assert reproduce.reproduce("cpu", ["fig7", "fig8"], tmp_path / "runs", tmp_path / "out", report_only=True) == 0
    assert len(calls) == 1  # fig8 has no runs here: no report for it
    (root, out), kwargs = calls[0]
    assert (root, out) == (tmp_path / "runs" / "fig7", tmp_path / "out" / "fig7")
    assert kwargs["title"] == "Figure 7: Procgen (memory mode), cpu budget"
    assert kwargs["threshold"] == 5.0  # half a level's 10, not MiniGrid's 0.8
    floor = tmp_path / "out" / "fig7" / "random_policy.json"  # played before the figure, which draws it
    assert played == [(specs.EXPERIMENTS["fig7"].envs["cpu"], floor, 96)]
    assert kwargs["floor"] == floor


def test_the_report_gives_every_claim_a_verdict_whichever_experiments_ran(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    text = report.write_report("cpu", out, ["fig6", "table1"]).read_text()
    assert text.count("**Verdict: ") == 8 and "### Figure 5:" in text and "### Table 2:" in text
    assert "**Verdict: inconclusive at this budget (not run)" in text and "### The RGB partial view" not in text
    (out / "fig6rgb").mkdir()  # the opt-in section appears once its results are there
    assert "### The RGB partial view" in report.write_report("cpu", out, ["fig5"]).read_text()
    assert [p.name for p in out.iterdir() if p.is_file()] == ["REPORT.md"]  # written whole: no partial file left


def test_the_rgb_section_sets_each_agent_against_its_symbolic_runs(tmp_path):
    out = tmp_path / "out"
    finals = {
        ("fig6", "ppo"): [0.96, 0.95, 0.97, 0.96, 0.96],
        ("fig6rgb", "ppo"): [0.50, 0.40, 0.45, 0.45, 0.45],
        ("fig6", "elsllm"): [0.96, 0.96, 0.95, 0.96, 0.96],
        ("fig6rgb", "elsllm"): [0.95, 0.96, 0.96, 0.96, 0.96],
    }
    for (exp, agent), values in finals.items():
        for seed, value in enumerate(values):
            run = out / exp / f"{agent}_DoorKey-5x5_s{seed}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(json.dumps({"env": "DoorKey-5x5", "agent": agent, "final_return": value}))
    section = report.write_report("cpu", out, ["fig6rgb"]).read_text().split("### The RGB partial view")[1]
    assert "| DoorKey-5x5 | ahead (+0.508, p 0.008)" in section  # ELSLLM vs PPO on RGB, then on the symbolic view:
    assert "| DoorKey-5x5 | level within ±" in section.split("on the symbolic view")[1]
    assert "| DoorKey-5x5 | ppo | 0.960 (5) | 0.450 (5) | lower (-0.510" in section
    assert "| DoorKey-5x5 | elsllm | 0.958 (5) | 0.958 (5) | level within ±" in section
    assert "| Unlock | ppo |" not in section and "| DoorKey-5x5 | helm |" not in section  # run on one view or none


def test_what_pretraining_buys_sets_figure6s_elsllm_against_the_two_controls(tmp_path):
    out = tmp_path / "out"
    finals = {  # pre-training ahead of no belief, level with a random-weight LM
        ("fig6", "elsllm"): [0.96, 0.95, 0.96, 0.97, 0.96],
        ("fig6", "ppo"): [0.10, 0.10, 0.10, 0.10, 0.10],  # another agent of fig6: not part of the section
        ("pretraining", "elsllm_random_lm"): [0.96, 0.96, 0.95, 0.96, 0.97],
        ("pretraining", "elsllm_zero_belief"): [0.50, 0.40, 0.45, 0.45, 0.45],
    }
    for env in ("DoorKey-5x5", "Unlock"):
        for (exp, agent), values in finals.items():
            for seed, value in enumerate(values):
                run = out / exp / f"{agent}_{env}_s{seed}"
                run.mkdir(parents=True)
                (run / "summary.json").write_text(json.dumps({"env": env, "agent": agent, "final_return": value}))
    probes = tmp_path / "probes" / "Unlock"
    probes.mkdir(parents=True)
    (probes / "probes.csv").write_text('feature,target,score,chance\nELSLLM h_t,pos_x,0.5,0.0\n'
                                       '"ELSLLM h_t, random LM weights",pos_x,0.6,0.0\n')
    text = report.write_report("cpu", out, ["pretraining"]).read_text()
    section = text.split("### What pre-training buys")[1].split("### Table 2")[0]
    assert "| DoorKey-5x5 | level within ±" in section and "| elsllm vs elsllm_random_lm | elsllm vs elsllm_zero" \
        in section
    assert "ahead (+0.510, p 0.032)" in section  # Holm over the family of four comparisons: 4 x 0.008
    assert "**ELSLLM ahead of a random-weight LM somewhere and behind it nowhere: inconclusive at this budget" \
        " (2 of 7 tasks decided).**" in section
    assert "| elsllm_zero_belief | 1.00 |" in section and "| elsllm_random_lm | 0.5" in section
    assert "| ELSLLM h_t, random LM weights | 0.60 |" in section and "ppo" not in section


def test_figure8_sets_the_area_under_the_curve_beside_the_final_return(tmp_path):
    out = tmp_path / "out"
    # every variant ends at 0.95; ELSLLM gets there after 100k frames, TrainLLM after 300k (runs at the plan's
    # 400k frames: a verdict reads no run shorter than its cell's plan)
    first = {"elsllm": 1, "elsllm_train_input": 1, "elsllm_train_llm": 3}
    for agent, late in first.items():
        for seed in range(5):
            run = out / "fig8" / f"{agent}_Unlock_s{seed}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(
                json.dumps({"env": "Unlock", "agent": agent, "frames": 400_000, "final_return": 0.95})
            )
            rows = [f"{i},{100_000 * (i + 1)},100,{0.0 if i < late else 0.95 - 0.01 * seed},10,1,4" for i in range(4)]
            (run / "metrics.csv").write_text(
                "iteration,frames,fps,episode_return,episode_length,success_rate,episodes\n" + "\n".join(rows) + "\n"
            )
    section = report.write_report("cpu", out, ["fig8"]).read_text().split("### Figure 8")[1]
    verdict_rows, auc_rows = section.split("The area under the return curve")
    # the verdict: the same final return as TrainInput; TrainLLM's curves still rise at the end
    assert "| Unlock | level within ±" in verdict_rows and "| still rising at 400k (+0.000) |" in verdict_rows
    assert "not part of the verdict" in auc_rows
    # the AUC: ELSLLM level with TrainInput (the same curve), ahead of TrainLLM (three quarters of its
    # curve at 0, against a quarter)
    assert "| Unlock | level within ±" in auc_rows and "ahead (+0.465, p 0.016)" in auc_rows


def test_a_cell_with_a_seed_that_collapsed_at_the_end_decides_nothing(tmp_path):
    out = tmp_path / "out"
    for agent in ("elsllm", "elsllm_train_input", "elsllm_train_llm"):  # every curve flat at 0.95 from 100k
        for seed in range(5):
            run = out / "fig8" / f"{agent}_Unlock_s{seed}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(
                json.dumps({"env": "Unlock", "agent": agent, "frames": 400_000, "final_return": 0.95})
            )
            fell = agent == "elsllm_train_input" and seed == 0  # solved, then collapsed in its last 20%
            rows = [f"{i},{100_000 * (i + 1)},100,{0.0 if fell and i == 3 else 0.95},10,1,4" for i in range(4)]
            (run / "metrics.csv").write_text(
                "iteration,frames,fps,episode_return,episode_length,success_rate,episodes\n" + "\n".join(rows) + "\n"
            )
    verdict_rows = report.write_report("cpu", out, ["fig8"]).read_text().split("### Figure 8")[1].split(
        "The area under the return curve")[0]
    row = next(line for line in verdict_rows.splitlines() if line.startswith("| Unlock |"))
    assert "| fell late at 400k (+0.000) |" in row and "| level within ±" in row


def test_figure7_judges_dodgeball_and_miner_and_shows_every_return(tmp_path):
    out = tmp_path / "out"
    # ELSLLM ahead on Dodgeball and Miner; on Caveflyer every agent low, HELM not run
    returns = {
        "procgen:dodgeball": {"elsllm": 4.0, "ppo": 2.0, "lstm_ppo": 2.0, "helm": 2.0},
        "procgen:miner": {"elsllm": 5.0, "ppo": 3.0, "lstm_ppo": 3.0, "helm": 3.0},
        "procgen:caveflyer": {"elsllm": 1.0, "ppo": 1.0, "lstm_ppo": 1.0},
    }
    for env, agents in returns.items():
        for agent, value in agents.items():
            for seed in range(6):  # six: a family of 8 comparisons reaches Holm's first step (5: p >= 0.008 x 8)
                run = out / "fig7" / f"{agent}_{env.replace(':', '-')}_s{seed}"
                run.mkdir(parents=True)
                (run / "summary.json").write_text(
                    json.dumps({"env": env, "agent": agent, "final_return": value + 0.1 * seed})
                )
    # the random policy: 0.5 on Miner's episodes, 1.1 on Caveflyer's; not played on Dodgeball
    (out / "fig7" / "random_policy.json").write_text(
        json.dumps(
            {
                "procgen:miner": {"episodes": 4, "returns": [0.0, 1.0, 0.0, 1.0]},
                "procgen:caveflyer": {"episodes": 4, "returns": [1.0, 1.2, 1.0, 1.2]},
            }
        )
    )
    section = report.write_report("cpu", out, ["fig7"]).read_text().split("### Figure 7")[1].split("###")[0]
    assert "**Verdict: holds.**" in section  # Maze and Caveflyer do not decide it
    assert "| procgen:miner | ahead (+2.000, p 0.017) |" in section  # Holm over the 8 comparisons made
    assert "| procgen:caveflyer | level within ±0.54 (+0.000, p 1.00) |" in section  # the power at 0.05 / 8
    means = section.split("Each agent's final return")[1]
    assert "| procgen:miner | 0.50 [0.00, 1.00] (4 episodes) | 3.25 [3.12, 3.38] (6), above random |" in means
    assert "| procgen:caveflyer | 1.10 [1.00, 1.20] (4 episodes) | 1.25 [1.12, 1.38] (6), level with random |" in means
    assert "| not run | 1.25 [1.12, 1.38] (6), level with random |" in means  # HELM, then ELSLLM on Caveflyer
    assert "| procgen:dodgeball | not played | 2.25 [2.12, 2.38] (6) |" in means
    assert "| procgen:maze | not played | not run | not run | not run | not run |" in means


def test_figure7_at_its_plan_s_three_seeds_is_inconclusive_by_budget_alone(tmp_path):
    out = tmp_path / "out"
    for env in specs.EXPERIMENTS["fig7"].envs["cpu"]:  # ELSLLM far ahead everywhere, at the plan's 3 seeds
        for agent, value in {"elsllm": 9.0, "ppo": 1.0, "lstm_ppo": 1.0, "helm": 1.0}.items():
            for seed in range(3):
                run = out / "fig7" / f"{agent}_{env.replace(':', '-')}_s{seed}"
                run.mkdir(parents=True)
                (run / "summary.json").write_text(
                    json.dumps({"env": env, "agent": agent, "final_return": value + 0.1 * seed}))
    section = report.write_report("cpu", out, ["fig7"]).read_text().split("### Figure 7")[1].split("###")[0]
    assert ("**Verdict: inconclusive by budget alone (3 seeds a cell, fewer than a comparison needs, at 50,000 "
            "frames a run: 0.2% of the paper's 25,000,000).**") in section
    assert "| procgen:miner | too few seeds (3 and 3; +8.000) |" in section
    assert report.by_budget_alone("paper", "fig7") is None  # the paper's plan has seeds enough
    assert report.by_budget_alone("cpu", "fig6") is None


def test_the_random_policy_is_played_once_per_task_and_episode_count(tmp_path, monkeypatch):
    path = tmp_path / "fig7" / "random_policy.json"
    import torch

    torch.manual_seed(1)
    state = torch.get_rng_state()
    first = reproduce.random_policy_returns(["DoorKey-5x5"], path, 2)
    assert len(first["DoorKey-5x5"]) == 2 and all(0.0 <= r <= 1.0 for r in first["DoorKey-5x5"])
    assert torch.equal(torch.get_rng_state(), state)  # the caller's generator untouched
    maze = []
    for caller_seed in (2, 3):  # seeded on its own: the same episodes whatever the caller's state
        torch.manual_seed(caller_seed)
        maze.append(reproduce.random_policy_returns(["RandomMaze"], tmp_path / f"maze{caller_seed}.json", 4))
    assert maze[0] == maze[1] and len(maze[0]["RandomMaze"]) == 4

    def refuse(*args, **kwargs):
        raise AssertionError("played again")

    import elsllm_rl.evaluation

    monkeypatch.setattr(elsllm_rl.evaluation, "run_episodes", refuse)
    assert reproduce.random_policy_returns(["DoorKey-5x5"], path, 2) == first  # read back, not played
    with pytest.raises(AssertionError, match="played again"):
        reproduce.random_policy_returns(["DoorKey-5x5"], path, 4)  # another episode count is played


@pytest.mark.long
@pytest.mark.procgen
def test_smoke_budget_runs_every_experiment_and_writes_a_verdict_per_claim(tmp_path):
    assert reproduce.reproduce("smoke", list(specs.PAPER_CLAIMS), tmp_path, parallel=1, in_process=True) == 0
    text = (tmp_path / "results" / "REPORT.md").read_text()
    for claim in (
        "Figure 5:",
        "Figure 6: ELSLLM best",
        "Figure 6: HELM significantly inferior",
        "Figure 6: LSTM-PPO mixed",
        "Table 1:",
        "Figure 7:",
        "Figure 8:",
        "Table 2:",
    ):
        assert f"### {claim}" in text, claim
    assert text.count("**Verdict: ") == 8
    for name in ("fig5", "fig6", "fig7", "fig8"):
        assert (tmp_path / "results" / name / "README.md").is_file(), name
    assert (tmp_path / "results" / "table2" / "value_error.json").is_file()
    assert "(2 episodes)" in text.split("### Figure 7")[1]  # the random policy's floor, played on Maze


def test_table2_pools_every_seed_and_keeps_committed_evaluations_without_their_checkpoints(tmp_path, monkeypatch):
    root, out = tmp_path / "runs", tmp_path / "out"
    frames = specs.EXPERIMENTS["fig6"].frames_for("Unlock", "cpu")

    def evaluation(seed, mse):
        return {
            "agent": "ppo",
            "seed": seed,
            "frames": frames,
            "value_error": {"mse": mse, "episode_mse": [mse, mse], "episode_length": [10, 10]},
        }

    (out / "table2").mkdir(parents=True)  # seed 0's evaluation is committed; its checkpoint is on another machine
    (out / "table2" / "ppo_Unlock_s0.json").write_text(json.dumps(evaluation(0, 0.01)))
    for seed, run_frames in ((1, frames), (2, frames // 2)):  # seed 2 has not finished: not evaluated
        run = root / "fig6" / f"ppo_Unlock_s{seed}"
        run.mkdir(parents=True)
        (run / "checkpoint.pt").write_bytes(b"")
        (run / "summary.json").write_text(json.dumps({"frames": run_frames}))
    calls = []

    def evaluate(run_dir, episodes, sample, value_error):
        calls.append((str(run_dir), episodes, sample, value_error))
        return evaluation(1, 0.03)

    monkeypatch.setattr(reproduce, "evaluate_run", evaluate)
    # seed 3 was evaluated at an earlier, shorter plan: kept, and not pooled with the plan's frames
    (out / "table2" / "ppo_Unlock_s3.json").write_text(json.dumps({**evaluation(3, 0.5), "frames": frames // 2}))
    reproduce.value_error_table("cpu", root, out, episodes=2)
    reproduce.value_error_table("cpu", root, out, episodes=2)  # already evaluated: not again
    assert calls == [(str(root / "fig6" / "ppo_Unlock_s1"), 2, True, True)]
    ppo = json.loads((out / "table2" / "value_error.json").read_text())["ppo"]
    assert ppo["seeds"] == [0, 1] and ppo["per_seed"] == {"0": 0.01, "1": 0.03}
    assert ppo["mse"] == pytest.approx(0.02) and ppo["states"] == 40
    text = report.write_report("cpu", out, ["table2"]).read_text()
    assert "| ppo | 0.0200 [" in text and "s0 0.0100, s1 0.0300" in text
    assert f"shorter than the plan's {frames:,} frames (kept under `table2/`): ppo seeds 3 ({frames // 2:,} frames)" \
        in text


def test_table1_reads_dtqns_greedy_evaluations_where_a_run_has_them(tmp_path):
    for seed, extra in ((0, {"final_eval_return": 0.9, "final_eval_episodes": 40}), (1, {})):
        run = tmp_path / f"dtqn_Unlock_s{seed}"
        run.mkdir()
        (run / "summary.json").write_text(json.dumps({"env": "Unlock", "agent": "dtqn", "final_return": 0.5, **extra}))
    assert report.read_finals(tmp_path, greedy=True)[("Unlock", "dtqn")] == [0.9, 0.5]
    assert report.read_finals(tmp_path)[("Unlock", "dtqn")] == [0.5, 0.5]


def test_a_level_cell_shows_a_p_below_001_to_three_decimals():
    """A difference real but under the practical margin reads level, and its p is not shown as 0.00."""
    small = report._cell(claims.Comparison("level", 0.006, 0.0016, 0.01, (7, 7)))
    assert small == "level within ±0.01 (+0.006, p 0.002)"
    assert report._cell(claims.Comparison("level", 0.006, 0.5, 0.01, (7, 7))) == "level within ±0.01 (+0.006, p 0.50)"


def test_the_helm_claims_per_task_line_gives_each_verdict_as_its_table_cell_does(tmp_path):
    """Not bare words: a *level* there says within what and a decided cell its difference and p."""
    out = tmp_path / "out"
    for agent, values in {"elsllm": [0.96, 0.95, 0.96, 0.97, 0.96], "helm": [0.96, 0.96, 0.95, 0.96, 0.96]}.items():
        for seed, value in enumerate(values):
            run = out / "fig6" / f"{agent}_DoorKey-5x5_s{seed}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(json.dumps({"env": "DoorKey-5x5", "agent": agent, "seed": seed,
                                                          "final_return": value}))
    text = report.write_report("cpu", out, ["fig6"]).read_text()
    line = next(x for x in text.splitlines() if x.startswith("ELSLLM vs HELM per task: "))
    cell = next(x for x in text.splitlines() if x.startswith("| DoorKey-5x5 |")).split(" | ")[-1].rstrip(" |")
    assert cell.startswith("level within ±") and line == f"ELSLLM vs HELM per task: DoorKey-5x5 {cell}."


def test_a_verdict_reads_only_runs_at_its_cells_planned_frames(tmp_path):
    """FourRooms' plan is 4,096,000 frames at the cpu budget: its shorter runs stay out of every
    verdict (named as shorter than the plan), and a cell never mixes the two budgets."""
    out = tmp_path / "out"
    planned = specs.EXPERIMENTS["fig6"].frames_for("FourRooms", "cpu", "elsllm")

    def runs(agent, value, frames, seeds):
        for seed in seeds:
            run = out / "fig6" / f"{agent}_FourRooms_s{seed}"
            run.mkdir(parents=True)
            (run / "summary.json").write_text(json.dumps(
                {"env": "FourRooms", "agent": agent, "seed": seed, "final_return": value, "frames": frames}))

    runs("elsllm", 0.9, 600_064, range(3))  # short: far ahead, but at another budget
    runs("ppo", 0.1, 600_064, range(3))
    assert set(report.short_runs(out / "fig6", "fig6", "cpu")) == {f"{a}_FourRooms_s{s}" for a in ("elsllm", "ppo")
                                                                   for s in range(3)}
    text = report.write_report("cpu", out, ["fig6"]).read_text()
    assert f"fig6 elsllm_FourRooms seeds 0, 1, 2 (600,064 frames; the plan's {planned:,})" in text
    assert "| FourRooms | not run (at the plan's frames and settings) |" in text  # nothing at the plan's frames yet
    runs("elsllm", 0.3, planned, range(3, 10))
    runs("ppo", 0.3, planned, range(3, 10))
    text = report.write_report("cpu", out, ["fig6"]).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| FourRooms | level within"))
    assert "(+0.000, p 1.00)" in row  # the 0.9-against-0.1 short runs are not in it
    assert report.short_runs(out / "fig6", "fig6", "cpu").keys() == {f"{a}_FourRooms_s{s}" for a in ("elsllm", "ppo")
                                                                      for s in range(3)}


def test_jobs_within_starts_what_ends_in_time_by_the_committed_clock_and_names_what_waits(tmp_path, monkeypatch):
    monkeypatch.setattr(plan, "measured_fps", lambda results: {("ppo", "grid"): 1000.0, ("elsllm", "grid"): 250.0})
    symbolic = ["env_options={obs_mode: symbolic}"]
    jobs = [Job.of_grid(tmp_path, "elsllm", "Unlock", seed, 900_000, symbolic) for seed in (0, 1)]  # 1 h each
    jobs += [Job.of_grid(tmp_path, "ppo", "Unlock", seed, 1_800_000, symbolic) for seed in (0, 1, 2)]  # 0.5 h each
    kept, lines = reproduce.jobs_within(jobs, 2, 1.5)
    assert [job.run.path.name for job in kept] == ["elsllm_Unlock_s0", "elsllm_Unlock_s1", "ppo_Unlock_s0",
                                                   "ppo_Unlock_s1"]
    assert lines[0].startswith("within 1.5 hours at --jobs 2") and "4 of 5 runs start, 1 wait" in lines[0]
    assert f"start {tmp_path / 'ppo_Unlock_s1'} (ends at about 1.5 h)" in lines[4]
    assert lines[-1] == f"  wait  {tmp_path / 'ppo_Unlock'} seeds 2 (0.5 h each)"
    # a run under way counts the frames it has left: PPO's seed 2, three quarters done, fits in 1.7 h
    assert len(reproduce.jobs_within(jobs, 2, 1.7)[0]) == 4
    under_way = jobs[-1].run.path
    under_way.mkdir(parents=True)
    (under_way / "checkpoint.pt").write_bytes(b"")
    (under_way / "metrics.csv").write_text("iteration,frames\n1,900000\n2,1350000\n")
    kept, lines = reproduce.jobs_within(jobs, 2, 1.7)
    assert len(kept) == 5 and f"resume {under_way} (from about 1,350,000 frames; ends at about 1.6 h)" in lines[5]
    # the RGB view is clocked slower than the symbolic one (the benchmark's ratio): an hour's run no longer fits
    rgb = Job.of_grid(tmp_path, "ppo", "Unlock", 0, 3_000_000, ["env_options={obs_mode: rgb}"])
    assert reproduce.jobs_within([rgb], 1, 1.0)[0] == []
