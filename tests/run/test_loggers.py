from __future__ import annotations

import logging

from elsllm_rl.run.loggers import Progress


def test_log_lines_are_throttled_and_the_last_one_is_kept(caplog):
    """Without the bar a run logs at most one line every log_every_s seconds, and its last
    iteration always: a run of one-frame iterations does not write a line a frame."""
    progress = Progress(total=100, frames_done=0, postfix={"ret": "episode_return"}, bar=False, log_every_s=3600)
    with caplog.at_level(logging.INFO, logger="elsllm_rl.training"):
        for frames in range(1, 101):
            progress.update({"frames": frames, "fps": 50.0, "episode_return": 0.5}, 1)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert lines[0].startswith("frames 1/100 fps 50 ret 0.500")
    assert lines[1].startswith("frames 100/100")
