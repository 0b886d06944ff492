from __future__ import annotations

import numpy as np
import pytest

from elsllm_rl.analysis import frames_to_return, return_auc


def test_frames_to_return_uses_an_episode_weighted_trailing_window():
    m = {
        "frames": np.array([1000.0, 2000, 3000, 4000, 5000]),
        "episode_return": np.array([0.5, 0.0, np.nan, 0.9, 0.9]),
        "episodes": np.array([1.0, 9, 0, 1, 1]),
    }
    # two rows a window: 0.5, 0.05, 0 (no episode in 3000's row), 0.9 at 4000
    assert frames_to_return(m, 0.8, window=1500) == 4000.0
    # three rows: at 4000 the nine failed episodes of 2000 still count (0.09); 0.9 at 5000
    assert frames_to_return(m, 0.8, window=2500) == 5000.0
    assert frames_to_return(m, 0.95, window=1500) is None
    assert frames_to_return(m, 0.8, window=10_000) is None  # 2.3 over 12 episodes
    assert frames_to_return(m, 0.5, window=500) == 1000.0
    assert frames_to_return(m, 0.5, window=1500) == 4000.0  # 1000's row alone is not a full window


def test_return_auc_rewards_learning_early():
    frames = np.arange(1, 11) * 1000.0
    episodes = np.full(10, 3.0)
    early = {"frames": frames, "episodes": episodes, "episode_return": np.where(frames > 2000, 0.9, 0.0)}
    late = {"frames": frames, "episodes": episodes, "episode_return": np.where(frames > 8000, 0.9, 0.0)}
    assert return_auc(early) == pytest.approx(0.9 * 0.8)
    assert return_auc(late) == pytest.approx(0.9 * 0.2)
    gaps = {"frames": frames, "episodes": np.where(frames == 5000, 0.0, 3.0),
            "episode_return": np.where(frames == 5000, np.nan, 0.5)}
    assert return_auc(gaps) == pytest.approx(0.5)  # an iteration without episodes holds the last return
    assert return_auc(early, total_frames=5000) == pytest.approx(0.9 * 3 / 5)
