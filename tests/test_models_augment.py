"""egogeom_models.augment: photometric changes that keep the geometry (and the black border)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom_models.augment import photometric_augment


def _fisheye_like(B=4, H=24, W=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = torch.randint(1, 256, (B, 3, H, W), generator=g, dtype=torch.uint8)
    yy, xx = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    circle = (yy - H / 2 + 0.5) ** 2 + (xx - W / 2 + 0.5) ** 2 <= (H / 2 - 1) ** 2
    return img * circle, circle


@given(st.integers(0, 2**40), st.floats(0.0, 1.0))
@settings(max_examples=25, deadline=None)
def test_deterministic_uint8_and_black_border_kept(seed, strength):
    img, circle = _fisheye_like()
    a = photometric_augment(img, strength, seed)
    b = photometric_augment(img, strength, seed)
    assert a.dtype == torch.uint8 and a.shape == img.shape
    assert torch.equal(a, b)
    assert (a[..., ~circle] == 0).all()  # nothing appears outside the image circle


def test_zero_strength_is_identity_and_changes_grow_with_strength():
    img, _ = _fisheye_like(B=16)
    assert torch.equal(photometric_augment(img, 0.0, 3), img)
    diffs = [
        (photometric_augment(img, s, 3).float() - img.float()).abs().mean().item()
        for s in (0.25, 1.0)
    ]
    assert 0 < diffs[0] < diffs[1]


def test_images_drawn_independently_over_leading_dims():
    img, _ = _fisheye_like(B=1)
    batch = img.expand(2, 3, 3, 24, 24).contiguous()  # (B, T, V, 3, H, W) minus one dim
    out = photometric_augment(batch, 1.0, 11)
    assert not torch.equal(out[0, 0], out[1, 1])
    assert not torch.equal(photometric_augment(img, 1.0, 1), photometric_augment(img, 1.0, 2))


def test_bad_input():
    with pytest.raises(TypeError, match="uint8"):
        photometric_augment(torch.zeros(1, 3, 4, 4), 0.5, 0)
    with pytest.raises(ValueError, match="shape"):
        photometric_augment(torch.zeros(1, 4, 4, 4, dtype=torch.uint8), 0.5, 0)
    with pytest.raises(ValueError, match="strength"):
        photometric_augment(torch.zeros(1, 3, 4, 4, dtype=torch.uint8), 1.5, 0)
