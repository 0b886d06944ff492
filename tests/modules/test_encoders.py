from __future__ import annotations

import pytest
import torch

from elsllm_rl.modules.encoders import ObservationEncoder, encoder_kind_for


@pytest.mark.parametrize(
    "shape,kind",
    [((7, 7, 3), "minigrid_symbolic"), ((9, 9, 3), "grid_rgb"), ((56, 56, 3), "minigrid_rgb"), ((3, 64, 64), "impala")],
)
def test_auto_kind_and_shapes(shape, kind):
    assert encoder_kind_for(shape) == kind
    for k in ("auto", "vit"):
        enc = ObservationEncoder(shape, 0, 255, features=32, kind=k)
        out = enc(torch.randint(0, 256, (2, 5, *shape), dtype=torch.uint8))
        assert out.shape == (2, 5, 32) and torch.isfinite(out).all()


def test_inputs_are_scaled_by_the_bounds():
    enc = ObservationEncoder((7, 7, 3), 0, torch.tensor([10.0, 5.0, 2.0]), features=8)
    torch.testing.assert_close(enc._inv_span[0, 0], torch.tensor([0.1, 0.2, 0.5]))


def test_bad_kind():
    with pytest.raises(ValueError, match="encoder kind"):
        ObservationEncoder((7, 7, 3), 0, 1, kind="resnet")


def test_chw_frames_run_in_nhwc_memory_with_the_same_result():
    """Procgen's CHW frames go through the convolutions channels-last (faster on oneDNN's
    CPU kernels, bench/impala_cnn.py); the features equal the NCHW path's, weights stay contiguous."""
    import torch

    from elsllm_rl.modules.encoders import ObservationEncoder

    enc = ObservationEncoder((3, 64, 64), 0, 255, features=32)
    assert enc.nhwc_input and enc.kind == "impala"
    obs = torch.randint(0, 256, (4, 3, 64, 64), dtype=torch.uint8)
    fast = enc(obs)
    enc.nhwc_input = False
    torch.testing.assert_close(fast, enc(obs), atol=1e-5, rtol=1e-5)
    assert all(p.is_contiguous() for p in enc.parameters())
    enc.nhwc_input = True
    batched = torch.vmap(enc)(obs[None].expand(2, -1, -1, -1, -1))  # GAE runs the critic under vmap
    torch.testing.assert_close(batched[0], fast, atol=1e-5, rtol=1e-5)
    assert not ObservationEncoder((7, 7, 3), 0, 10, features=8).nhwc_input  # HWC grids: NHWC after their permute


def test_flat_encoder_is_the_scaled_observation_flattened():
    import torch

    from elsllm_rl.modules.encoders import ObservationEncoder

    enc = ObservationEncoder((7, 7, 3), 0, torch.tensor([10.0, 5.0, 2.0]), features=64, kind="flat")
    obs = torch.randint(0, 3, (2, 5, 7, 7, 3), dtype=torch.uint8)
    out = enc(obs)
    assert out.shape == (2, 5, 147) and enc.features == 147 and not list(enc.parameters())
    expected = (obs.float() / torch.tensor([10.0, 5.0, 2.0])).reshape(2, 5, 147)  # HWC order, as SB3's
    torch.testing.assert_close(out, expected)
