"""RunDir: how far a run under way has got (what the dry run and `--hours` clock)."""
from __future__ import annotations

from elsllm_rl.run import RunDir


def test_a_run_under_way_says_how_far_it_has_got(tmp_path):
    run = RunDir(tmp_path / "ppo_Unlock_s0")
    assert run.frames_done() == 0  # no directory yet
    run.path.mkdir()
    (run.path / "metrics.csv").write_text("iteration,frames\n1,2048\n2,4096\n")
    assert run.frames_done() == 0  # no checkpoint: a new run starts from frame 0
    (run.path / "checkpoint.pt").write_bytes(b"")
    assert run.frames_done() == 4096
    (run.path / "metrics.csv").write_text("iteration,frames\n")  # a resumption's fresh file, no row yet
    assert run.frames_done() == 0
