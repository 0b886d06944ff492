from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from elsllm_rl.modules import JohnsonLindenstraussProjection, jl_failure_bound


@pytest.mark.parametrize("scale", ["paper", "jl"])
@pytest.mark.parametrize("eps", [0.2, 0.3])
def test_jl_lemma_holds_empirically(scale, eps):
    d_in, d_emb = 154, 384
    failures, total = 0, 0
    for seed in range(20):
        jlp = JohnsonLindenstraussProjection(d_in, d_emb, scale=scale, seed=seed)
        x = torch.rand(201, d_in)
        d = x[1:] - x[:-1]  # 200 difference vectors of token pairs
        ratio = (jlp.project(d) ** 2).sum(-1) / (jlp.norm_factor * (d**2).sum(-1))
        failures += int(((ratio - 1).abs() > eps).sum())
        total += d.shape[0]
    assert failures / total <= jl_failure_bound(eps, d_emb)


def test_norm_factor_is_the_expected_distortion():
    d_in, d_emb = 50, 300
    for scale, c in (("paper", d_in), ("jl", 1.0)):
        jlp = JohnsonLindenstraussProjection(d_in, d_emb, scale=scale, seed=1)
        assert jlp.norm_factor == c
        torch.testing.assert_close(jlp.weight.var().item(), (c / d_emb), rtol=0.05, atol=0)


def test_projection_is_a_seeded_buffer_and_a_td_module():
    a = JohnsonLindenstraussProjection(10, 32, seed=3)
    b = JohnsonLindenstraussProjection(10, 32, seed=3)
    c = JohnsonLindenstraussProjection(10, 32, seed=4)
    assert torch.equal(a.weight, b.weight) and not torch.equal(a.weight, c.weight)
    assert list(a.parameters()) == [] and "weight" in dict(a.named_buffers())
    td = a(TensorDict({"token": torch.ones(2, 10)}, batch_size=[2]))
    torch.testing.assert_close(td["query"], torch.ones(2, 10) @ a.weight.T)


def test_bad_inputs():
    with pytest.raises(ValueError, match="scale"):
        JohnsonLindenstraussProjection(10, 32, scale="xavier")
    with pytest.raises(ValueError, match="positive"):
        JohnsonLindenstraussProjection(0, 32)
    jlp = JohnsonLindenstraussProjection(10, 32)
    with pytest.raises(ValueError, match="tokens of size 10"):
        jlp.project(torch.zeros(3, 11))
    with pytest.raises(ValueError):
        jl_failure_bound(1.5, 10)
