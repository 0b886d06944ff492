"""Linear probes scored on held-out episodes: ridge (R²) and multinomial logistic (accuracy).

Episodes, not steps, are split into training, validation and test sets, so that no
episode is on both sides (the steps of one episode are strongly correlated). The
regularisation is chosen on the validation episodes, the probe fitted on the training
episodes is scored on the test episodes, and the score gets a percentile-bootstrap
interval over test episodes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["ProbeResult", "episode_split", "probe_continuous", "probe_discrete"]

RIDGE_ALPHAS = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3, 1e4)
LOGISTIC_L2 = (1e-4, 1e-3, 1e-2)


@dataclass
class ProbeResult:
    """A probe's test score: ``metric`` is ``"R2"`` or ``"accuracy"``; ``low``/``high`` the
    95% bootstrap interval over test episodes; ``chance`` the score of predicting the
    training mean (R²) or the training majority class (accuracy); ``regularisation`` the
    value chosen on the validation episodes."""

    metric: str
    score: float
    low: float
    high: float
    chance: float
    regularisation: float
    test_episodes: int


def episode_split(episode: torch.Tensor, seed: int = 0, fractions=(0.6, 0.2, 0.2)) -> torch.Tensor:
    """``0`` (train), ``1`` (validation) or ``2`` (test) for every step, by episode.

    Examples:
        >>> ep = torch.arange(10).repeat_interleave(5)
        >>> part = episode_split(ep, seed=0)
        >>> all(len(set(part[ep == e].tolist())) == 1 for e in range(10))
        True
    """
    ids = torch.unique(episode)
    order = ids[torch.randperm(len(ids), generator=torch.Generator().manual_seed(seed))]
    n_train = max(1, round(fractions[0] * len(ids)))
    n_val = max(1, round(fractions[1] * len(ids)))
    part_of = torch.full((int(ids.max()) + 1,), 2, dtype=torch.long)
    part_of[order[:n_train]] = 0
    part_of[order[n_train : n_train + n_val]] = 1
    return part_of[episode]


def _standardise(x: torch.Tensor, train: torch.Tensor) -> torch.Tensor:
    mean = x[train].mean(0)
    std = x[train].std(0).clamp_min(1e-6)
    return (x - mean) / std


def _bootstrap(stats: np.ndarray, score_fn, seed: int, resamples: int = 1000) -> tuple[float, float]:
    """Interval of ``score_fn(summed stats)`` over episodes resampled with replacement."""
    rng = np.random.default_rng(seed)
    e = stats.shape[0]
    counts = np.stack([np.bincount(rng.integers(0, e, e), minlength=e) for _ in range(resamples)])
    scores = score_fn(counts @ stats)
    low, high = np.quantile(scores, [0.025, 0.975])
    return float(low), float(high)


def _episode_stats(episode: np.ndarray, columns: list[np.ndarray]) -> np.ndarray:
    """``(E, C)``: per-episode sums of each column."""
    _, inverse = np.unique(episode, return_inverse=True)
    out = np.zeros((inverse.max() + 1, len(columns)))
    for c, col in enumerate(columns):
        np.add.at(out[:, c], inverse, col)
    return out


def _r2_from_sums(s: np.ndarray) -> np.ndarray:
    # columns: n, sum y, sum y^2, sse
    n, sy, syy, sse = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
    sst = syy - sy**2 / np.maximum(n, 1)
    return 1.0 - sse / np.maximum(sst, 1e-12)


def probe_continuous(
    features: torch.Tensor, targets: torch.Tensor, episode: torch.Tensor, part: torch.Tensor, seed: int = 0
) -> list[ProbeResult]:
    """Ridge probes of the ``(S, K)`` continuous ``targets`` from ``(S, D)`` ``features``.

    One eigendecomposition of the training Gram matrix serves every alpha; each target
    gets the alpha of :data:`RIDGE_ALPHAS` with the best validation R².
    """
    x = _standardise(features.double(), part == 0)
    y = targets.double()
    train, val, test = (part == 0), (part == 1), (part == 2)
    x_mean, y_mean = x[train].mean(0), y[train].mean(0)
    xt, yt = x[train] - x_mean, y[train] - y_mean
    if xt.shape[1] <= xt.shape[0]:
        evals, evecs = torch.linalg.eigh(xt.T @ xt)
        proj = evecs.T @ (xt.T @ yt)  # (D, K)

        def weights(alpha):
            return evecs @ (proj / (evals.clamp_min(0) + alpha)[:, None])
    else:  # more features than samples: the dual form
        evals, evecs = torch.linalg.eigh(xt @ xt.T)
        proj = evecs.T @ yt

        def weights(alpha):
            return xt.T @ (evecs @ (proj / (evals.clamp_min(0) + alpha)[:, None]))

    def predict(w, rows, k):
        return (x[rows] - x_mean) @ w + y_mean[k]

    best = []
    for k in range(y.shape[1]):
        scores = []
        for alpha in RIDGE_ALPHAS:
            pred = predict(weights(alpha)[:, k], val, k)
            sse = ((y[val, k] - pred) ** 2).sum()
            sst = ((y[val, k] - y[val, k].mean()) ** 2).sum().clamp_min(1e-12)
            scores.append(float(1 - sse / sst))
        best.append(RIDGE_ALPHAS[int(np.argmax(scores))])
    results = []
    ep_test = episode[test].numpy()
    for k, alpha in enumerate(best):
        truth = y[test, k]
        pred = predict(weights(alpha)[:, k], test, k)
        yk = truth.numpy()
        stats = _episode_stats(ep_test, [np.ones_like(yk), yk, yk**2, ((truth - pred) ** 2).numpy()])
        chance_stats = _episode_stats(ep_test, [np.ones_like(yk), yk, yk**2, ((truth - y_mean[k]) ** 2).numpy()])
        low, high = _bootstrap(stats, _r2_from_sums, seed)
        results.append(ProbeResult(
            "R2", float(_r2_from_sums(stats.sum(0))), low, high, float(_r2_from_sums(chance_stats.sum(0))), alpha,
            len(np.unique(ep_test)),
        ))
    return results


def _fit_logistic(x: torch.Tensor, y: torch.Tensor, classes: int, l2: float) -> torch.Tensor:
    w = torch.zeros(x.shape[1] + 1, classes, dtype=x.dtype, requires_grad=True)
    xb = torch.cat([x, torch.ones(x.shape[0], 1, dtype=x.dtype)], 1)
    opt = torch.optim.LBFGS([w], lr=1.0, max_iter=100, line_search_fn="strong_wolfe", tolerance_grad=1e-6)

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(xb @ w, y) + l2 * (w[:-1] ** 2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach()


def _logits(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return x @ w[:-1] + w[-1]


def probe_discrete(
    features: torch.Tensor, target: torch.Tensor, classes: int, episode: torch.Tensor, part: torch.Tensor,
    seed: int = 0,
) -> ProbeResult | None:
    """A multinomial logistic probe of a discrete ``(S,)`` target; ``None`` when the
    training episodes hold only one class (nothing to learn)."""
    x = _standardise(features.float(), part == 0)
    y = target.long()
    train, val, test = (part == 0), (part == 1), (part == 2)
    if len(torch.unique(y[train])) < 2:
        return None
    scores, fits = [], []
    for l2 in LOGISTIC_L2:
        w = _fit_logistic(x[train], y[train], classes, l2)
        fits.append(w)
        scores.append(float((_logits(x[val], w).argmax(-1) == y[val]).float().mean()))
    i = int(np.argmax(scores))
    correct = (_logits(x[test], fits[i]).argmax(-1) == y[test]).double().numpy()
    majority = int(torch.bincount(y[train], minlength=classes).argmax())
    chance = float((y[test] == majority).double().mean())
    ep_test = episode[test].numpy()
    stats = _episode_stats(ep_test, [np.ones_like(correct), correct])
    low, high = _bootstrap(stats, lambda s: s[..., 1] / np.maximum(s[..., 0], 1), seed)
    return ProbeResult("accuracy", float(correct.mean()), low, high, chance, LOGISTIC_L2[i], len(np.unique(ep_test)))
