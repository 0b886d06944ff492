"""The probe engine: every feature set against every latent target, on held-out episodes."""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

import torch

from elsllm_rl.probes.data import ProbeData
from elsllm_rl.probes.features import FeatureSpec, compute_features
from elsllm_rl.probes.linear import (
    episode_split,
    probe_continuous,
    probe_discrete,
)

__all__ = ["run_probes"]

logger = logging.getLogger(__name__)


def run_probes(
    data: ProbeData,
    specs: Sequence[FeatureSpec],
    seed: int = 0,
    on_feature: Callable[[FeatureSpec, list[dict]], None] | None = None,
) -> list[dict]:
    """Fits and scores a linear probe of every target of ``data`` on every feature set.

    Episodes are split 60/20/20 into training, validation and test sets (seeded; each
    episode on one side only). Continuous targets get ridge regression (R²), discrete ones
    multinomial logistic regression (accuracy); a discrete target with one class in the
    training episodes is reported as constant (score NaN).

    Returns:
        One row per (feature set, target): ``feature``, ``target``, ``metric``, ``score``,
        ``low``, ``high`` (95% bootstrap over test episodes), ``chance``,
        ``regularisation``, ``test_episodes``, ``dims`` and ``seconds`` (the feature's
        computation and its probes).

    Examples:
        >>> from elsllm_rl.probes.data import collect_probe_data
        >>> from elsllm_rl.probes.features import FeatureSpec
        >>> data = collect_probe_data("DoorKey-5x5", num_envs=4, steps=60, env_options={"obs_mode": "symbolic"})
        >>> rows = run_probes(data, [FeatureSpec("token (memory-free)", "token")])
        >>> sorted({r["metric"] for r in rows})
        ['R2', 'accuracy']
    """
    flat_episode = data.episode.reshape(-1)
    part = episode_split(flat_episode, seed)
    continuous = [t for t in data.targets if t.kind == "continuous"]
    discrete = [t for t in data.targets if t.kind == "discrete"]
    y_cont = torch.stack([data.latents[t.name].reshape(-1) for t in continuous], 1) if continuous else None
    cache: dict = {}
    rows: list[dict] = []
    for spec in specs:
        t0 = time.perf_counter()
        feats = compute_features(data, spec, seed, cache)
        x = feats.reshape(-1, feats.shape[-1])
        found = []
        if continuous:
            for target, res in zip(continuous, probe_continuous(x, y_cont, flat_episode, part, seed), strict=True):
                found.append((target, res))
        for target in discrete:
            found.append((target, probe_discrete(x, data.latents[target.name].reshape(-1), target.classes,
                                                 flat_episode, part, seed)))
        seconds = time.perf_counter() - t0
        block = []
        for target, res in found:
            row = {"feature": spec.name, "target": target.name, "dims": int(x.shape[-1]), "seconds": seconds}
            if res is None:
                row.update(metric="accuracy", score=float("nan"), low=float("nan"), high=float("nan"),
                           chance=float("nan"), regularisation=float("nan"), test_episodes=0)
            else:
                row.update(metric=res.metric, score=res.score, low=res.low, high=res.high, chance=res.chance,
                           regularisation=res.regularisation, test_episodes=res.test_episodes)
            block.append(row)
        rows += block
        logger.info("probe %s: %.1f s", spec.name, seconds)
        if on_feature is not None:
            on_feature(spec, block)
    return rows
