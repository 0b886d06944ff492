from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from elsllm_rl.modules import HopfieldRetrieval, JohnsonLindenstraussProjection

V, D, D_IN = 100, 16, 6


@pytest.fixture
def E():
    return torch.randn(V, D)


def _reference(E, q, beta, similarity="dot"):
    s = E @ q.T if similarity == "dot" else (E / E.norm(dim=-1, keepdim=True)) @ (q / q.norm(dim=-1, keepdim=True)).T
    return torch.softmax(beta * s.T, -1) @ E


def test_beta_zero_is_vocabulary_mean(E):
    out = HopfieldRetrieval(E, beta=0.0).retrieve(torch.randn(5, D))
    torch.testing.assert_close(out, E.mean(0).expand(5, D))


@pytest.mark.parametrize("similarity", ["dot", "cosine"])
def test_beta_inf_is_exactly_the_argmax_row(E, similarity):
    q = torch.randn(7, D)
    out = HopfieldRetrieval(E, beta=math.inf, similarity=similarity).retrieve(q)
    s = E @ q.T if similarity == "dot" else (E / E.norm(dim=-1, keepdim=True)) @ q.T
    assert torch.equal(out, E[s.argmax(0)])


@pytest.mark.parametrize("similarity", ["dot", "cosine"])
@pytest.mark.parametrize("beta", [0.3, 2.0, 40.0])
def test_finite_beta_is_the_softmax_mix(E, similarity, beta):
    q = torch.randn(4, D)
    out = HopfieldRetrieval(E, beta=beta, similarity=similarity).retrieve(q)
    torch.testing.assert_close(out, _reference(E, q, beta, similarity))


def test_large_beta_approaches_argmax(E):
    q = torch.randn(3, D)
    soft = HopfieldRetrieval(E, beta=1e4).retrieve(q)
    hard = HopfieldRetrieval(E, beta=math.inf).retrieve(q)
    torch.testing.assert_close(soft, hard, atol=1e-4, rtol=0)


@pytest.mark.parametrize("similarity", ["dot", "cosine"])
@pytest.mark.parametrize("beta", [0.5, 5.0, math.inf])
def test_folded_equals_unfolded(E, similarity, beta):
    jlp = JohnsonLindenstraussProjection(D_IN, D, seed=0)
    x = torch.rand(9, D_IN)
    folded = HopfieldRetrieval(E, beta, similarity=similarity, projection=jlp)
    unfolded = HopfieldRetrieval(E, beta, similarity=similarity)
    assert folded.in_keys == ["token"] and unfolded.in_keys == ["query"]
    torch.testing.assert_close(folded.retrieve(x), unfolded.retrieve(jlp.project(x)), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("beta", [0.5, 8.0, math.inf])
@pytest.mark.parametrize("top_k", [None, 5])
def test_chunked_equals_unchunked(E, beta, top_k):
    q = torch.randn(6, D)
    whole = HopfieldRetrieval(E, beta, chunk_size=0, top_k=top_k).retrieve(q)
    chunked = HopfieldRetrieval(E, beta, chunk_size=7, top_k=top_k).retrieve(q)
    torch.testing.assert_close(chunked, whole, atol=1e-5, rtol=1e-5)


def test_top_k_mixes_the_k_best_rows(E):
    q = torch.randn(4, D)
    out = HopfieldRetrieval(E, beta=3.0, top_k=5).retrieve(q)
    s = q @ E.T
    vals, idx = s.topk(5, -1)
    ref = (torch.softmax(3.0 * vals, -1).unsqueeze(-1) * E[idx]).sum(1)
    torch.testing.assert_close(out, ref)
    full = HopfieldRetrieval(E, beta=3.0, top_k=V).retrieve(q)
    torch.testing.assert_close(full, _reference(E, q, 3.0), atol=1e-5, rtol=1e-5)


def test_retrieval_cache_returns_the_computed_values(E):
    q = torch.randn(5, D)
    q = torch.cat([q, q[:2]])  # repeats
    plain = HopfieldRetrieval(E, beta=2.0)
    cached = HopfieldRetrieval(E, beta=2.0, cache_size=4)
    for _ in range(3):
        torch.testing.assert_close(cached.retrieve(q), plain.retrieve(q))
    assert cached.cache_hits > 0 and len(cached._cache) <= 4


def test_td_module_keys(E):
    mhn = HopfieldRetrieval(E, beta=1.0, in_keys=["q"], out_keys=["e"])
    td = mhn(TensorDict({"q": torch.randn(2, 3, D)}, batch_size=[2, 3]))
    assert td["e"].shape == (2, 3, D)


def test_bad_inputs(E):
    for beta in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="beta"):
            HopfieldRetrieval(E, beta=beta)
    with pytest.raises(ValueError, match="similarity"):
        HopfieldRetrieval(E, similarity="l2")
    with pytest.raises(ValueError, match="size 16"):
        HopfieldRetrieval(E).retrieve(torch.randn(2, 15))
    with pytest.raises(ValueError, match="maps to 8"):
        HopfieldRetrieval(E, projection=JohnsonLindenstraussProjection(D_IN, 8))
    with pytest.raises(ValueError, match="top_k"):
        HopfieldRetrieval(E, top_k=V + 1)
