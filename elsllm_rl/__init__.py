"""elsllm_rl: ELSLLM belief states from a frozen pre-trained LM, on TorchRL."""
from __future__ import annotations

from elsllm_rl.envs import make_env
from elsllm_rl.transforms import ActionObservationToken, BeliefTransform, EpisodeStatistics

__version__ = "0.1.0"

__all__ = ["ActionObservationToken", "BeliefTransform", "EpisodeStatistics", "make_env", "__version__"]
