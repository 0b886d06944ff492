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
