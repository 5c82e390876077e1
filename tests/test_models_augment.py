"""egogeom_models.augment: photometric changes that keep the geometry (and the black border)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom_models.augment import augment_images, cutout, photometric_augment, shuffle_channels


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


@given(st.integers(0, 2**40), st.floats(0.0, 1.0))
@settings(max_examples=25, deadline=None)
def test_shuffle_channels_permutes_each_image_and_is_deterministic(seed, p):
    img, circle = _fisheye_like(B=6)
    out = shuffle_channels(img, p, seed)
    assert torch.equal(out, shuffle_channels(img, p, seed))
    for a, b in zip(img, out, strict=True):
        # every output channel is one input channel, each used once
        src = [next(k for k in range(3) if torch.equal(b[c], a[k])) for c in range(3)]
        assert sorted(src) == [0, 1, 2]
    assert (out[..., ~circle] == 0).all()


def test_shuffle_channels_probability_edges():
    img, _ = _fisheye_like(B=64)
    assert torch.equal(shuffle_channels(img, 0.0, 5), img)
    moved = (shuffle_channels(img, 1.0, 5) != img).flatten(1).any(1).float().mean().item()
    assert 0.6 < moved < 0.95  # 5/6 of the permutations move something


@given(st.integers(0, 2**40))
@settings(max_examples=25, deadline=None)
def test_cutout_one_flat_rectangle_inside_the_circle(seed):
    img, circle = _fisheye_like(B=5, H=36, W=36, seed=1)
    img[..., circle] = img[..., circle].clamp_min(1)  # no black pixel inside the circle
    out = cutout(img, 1.0, seed, sides=(0.2, 0.5))
    assert torch.equal(out, cutout(img, 1.0, seed, sides=(0.2, 0.5)))
    assert (out[..., ~circle] == 0).all()
    for a, b in zip(img, out, strict=True):
        changed = (a != b).any(0)
        ys, xs = torch.nonzero(changed, as_tuple=True)
        if len(ys) == 0:  # the colour drawn equals the image everywhere: impossible in practice
            continue
        box = torch.zeros_like(changed)
        box[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1] = True
        # the changed pixels fill one axis-aligned box (inside the circle) of at most half the
        # side (a pixel that already had the drawn colour is the only one left unchanged) ...
        assert changed[box & circle].float().mean() > 0.95
        assert ys.max() - ys.min() < 18 and xs.max() - xs.min() < 18
        # ... filled with one colour
        colours = b[:, changed].T.unique(dim=0)
        assert len(colours) == 1


def test_cutout_probability_and_bad_input():
    img, _ = _fisheye_like(B=8)
    assert torch.equal(cutout(img, 0.0, 1), img)
    with pytest.raises(ValueError, match="p"):
        cutout(img, 1.5, 0)
    with pytest.raises(ValueError, match="sides"):
        cutout(img, 0.5, 0, sides=(0.0, 0.5))
    with pytest.raises(ValueError, match="p"):
        shuffle_channels(img, -0.1, 0)
    with pytest.raises(TypeError, match="uint8"):
        shuffle_channels(img.float(), 0.5, 0)


def test_augment_images_composes_the_steps():
    img, _ = _fisheye_like(B=4)
    assert torch.equal(augment_images(img, 3), img)
    both = augment_images(img, 3, photometric=0.5, channel_shuffle=1.0, cutout_p=1.0)
    by_hand = cutout(shuffle_channels(photometric_augment(img, 0.5, 3), 1.0, 4), 1.0, 5)
    assert torch.equal(both, by_hand)


@given(st.integers(0, 2**40), st.floats(0.05, 1.0))
@settings(max_examples=25, deadline=None)
def test_colour_matrix_equals_the_steps_one_after_another(seed, strength):
    # balance, then saturation toward the pixel's grey, then contrast about the image mean and
    # brightness, applied in turn, equal the single matrix + offset the augmentation applies
    from egogeom_models.augment import _draw_photometric, colour_matrix

    n = 6
    draw = _draw_photometric((n, 3, 5, 7), strength, seed)
    x = torch.rand((n, 3, 35), generator=torch.Generator().manual_seed(seed % 1000))
    mean = x.mean((1, 2), keepdim=True)
    y = x * draw["balance"][..., None]
    grey = y.mean(1, keepdim=True)
    y = grey + (y - grey) * draw["saturation"]
    y = (mean + (y - mean) * draw["contrast"]) * draw["brightness"]
    A, offset = colour_matrix(draw, mean)
    torch.testing.assert_close(A @ x + offset, y, rtol=1e-5, atol=1e-6)
