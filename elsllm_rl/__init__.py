"""elsllm_rl: ELSLLM belief states from a frozen pre-trained LM, on TorchRL."""
from __future__ import annotations

from elsllm_rl._legacy_gym import import_legacy_gym_quietly

import_legacy_gym_quietly()  # before TorchRL, which imports procgen and with it gym

from elsllm_rl.envs import make_env  # noqa: E402
from elsllm_rl.transforms import (  # noqa: E402
    ActionObservationToken,
    BeliefTransform,
    EpisodeStatistics,
)

__version__ = "0.1.0"

__all__ = ["ActionObservationToken", "BeliefTransform", "EpisodeStatistics", "__version__", "make_env"]
