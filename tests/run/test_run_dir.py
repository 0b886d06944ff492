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


def test_the_summary_records_the_torch_threads_the_run_finished_with(tmp_path):
    import json

    import torch

    from elsllm_rl.run import EpisodeLog

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        run = RunDir(tmp_path / "ppo_Unlock_s0")
        run.path.mkdir()
        log = EpisodeLog()
        log.add(2048, {"episode_return": torch.tensor([0.5]), "episode_length": torch.tensor([10.0]),
                       "episode_success": torch.tensor([1.0])})
        cfg = {"agent": "ppo", "env": "Unlock", "seed": 0, "final_window": 20480}
        summary = run.finish(cfg, 2048, log)
        assert summary["torch_threads"] == 1
        assert json.loads((run.path / "summary.json").read_text())["torch_threads"] == 1
        assert summary["final_return"] == 0.5
    finally:
        torch.set_num_threads(before)


def test_a_runs_threads_come_from_its_summary_then_its_config(tmp_path):
    import json

    run = RunDir(tmp_path / "ppo_Unlock_s0")
    run.path.mkdir()
    assert run.torch_threads() is None  # nothing written yet
    (run.path / "config.json").write_text(json.dumps({"threads": None}))
    assert run.torch_threads() is None  # threads: null, all the machine's cores
    (run.path / "config.json").write_text(json.dumps({"threads": 1}))
    assert run.torch_threads() == 1
    (run.path / "summary.json").write_text(json.dumps({"torch_threads": 2}))
    assert run.torch_threads() == 2  # what the finishing process used wins over the request
