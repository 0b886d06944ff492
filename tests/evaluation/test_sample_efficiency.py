from __future__ import annotations

import numpy as np

from elsllm_rl.evaluation import frames_to_return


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
