"""The one job pool."""
from __future__ import annotations

import sys

import pytest

from elsllm_rl.experiments.jobs import Job, run_jobs
from elsllm_rl.run import RunDir


def test_the_pool_prints_whole_lines_when_runs_go_two_at_a_time(tmp_path, capfd, monkeypatch):
    monkeypatch.setattr(Job, "command", lambda self: [sys.executable, "-c", "pass"])
    todo = [Job(RunDir(tmp_path / f"run{i}"), ()) for i in range(8)]
    assert run_jobs(todo, 2, tag="pool") == 0
    lines = capfd.readouterr().out.splitlines()
    assert len(lines) == 16 and all(line.startswith("[pool] ") and line.count("[pool]") == 1 for line in lines)
    assert sorted(line for line in lines if "finished" in line) == sorted(
        f"[pool] finished: {j.run.path}" for j in todo
    )


def test_one_job_at_a_time_stops_at_the_first_failure_and_a_checkpoint_resumes(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(
        Job, "command", lambda self: ran.append(self.run.path.name) or [sys.executable, "-c", "raise SystemExit(3)"]
    )
    assert run_jobs([Job(RunDir(tmp_path / "a"), ()), Job(RunDir(tmp_path / "b"), ())], 1) == 3
    assert ran == ["a"]
    with pytest.raises(ValueError, match="at least 1"):
        run_jobs([], 0)
    run = RunDir(tmp_path / "c")
    run.path.mkdir()
    (run.path / "checkpoint.pt").write_bytes(b"")
    assert Job(run, ("agent=ppo",)).arguments() == ["agent=ppo", f"resume={run.path}", "progress=false"]


def test_a_listing_says_whether_a_job_starts_afresh_or_resumes_and_from_where(tmp_path):
    job = Job.of_grid(tmp_path, "ppo", "FourRooms", 4, 4_096_000)
    assert job.describe() == f"start {job.run.path}"
    assert job.describe("ends at about 0.5 h") == f"start {job.run.path} (ends at about 0.5 h)"
    job.run.path.mkdir()
    (job.run.path / "checkpoint.pt").write_bytes(b"")
    (job.run.path / "metrics.csv").write_text("iteration,frames\n1,2048\n1000,2048000\n")
    assert job.describe() == f"resume {job.run.path} (from about 2,048,000 frames)"
    assert job.describe("ends at about 0.5 h") == (f"resume {job.run.path} (from about 2,048,000 frames; "
                                                   "ends at about 0.5 h)")
