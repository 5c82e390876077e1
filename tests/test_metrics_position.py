"""MPJPE, PA-MPJPE (Umeyama), PCK: invariances, closed forms, scipy references, gradients."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from egogeom import metrics as M

seeds = st.integers(0, 2**31 - 1)


def pose(seed, shape=(15,), dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, 3, generator=g, dtype=dtype) * 0.4


def similarity(seed, n=()):
    rng = np.random.default_rng(seed)
    r = torch.tensor(Rotation.random(int(np.prod(n)) or 1, random_state=rng).as_matrix()).reshape(
        *n, 3, 3
    )
    s = torch.tensor(rng.uniform(0.2, 5.0, size=n))
    t = torch.tensor(rng.normal(size=(*n, 3)) * 3)
    return s, r, t


def apply(x, s, r, t):
    return s[..., None, None] * (x @ r.mT) + t[..., None, :]


def reference_umeyama(x, y):
    """Independent SVD-based Umeyama with reflection fix (numpy)."""
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, d, vt = np.linalg.svd(yc.T @ xc / len(x))
    s_fix = np.diag([1, 1, np.sign(np.linalg.det(u) * np.linalg.det(vt))])
    r = u @ s_fix @ vt
    scale = np.trace(np.diag(d) @ s_fix) / (xc**2).sum(1).mean()
    return scale * xc @ r.T + my


@given(seeds)
def test_mpjpe_symmetric_and_translation_sensitive(seed):
    p, g = pose(seed, (4, 15)), pose(seed + 1, (4, 15))
    assert torch.allclose(M.mpjpe(p, g), M.mpjpe(g, p))
    d = torch.tensor([0.0, 0.3, -0.4])  # |d| = 0.5 m
    assert torch.allclose(M.mpjpe(g + d, g), torch.tensor(500.0, dtype=torch.float64))
    assert M.mpjpe(g, g) == 0


@given(seeds)
def test_pa_mpjpe_similarity_invariant_and_bounded(seed):
    p, g = pose(seed, (3, 15)), pose(seed + 7, (3, 15))
    s, r, t = similarity(seed, (3,))
    base = M.pa_mpjpe(p, g, reduction="none")
    moved = M.pa_mpjpe(apply(p, s, r, t), g, reduction="none")
    assert torch.allclose(base, moved, atol=1e-8)
    assert M.pa_mpjpe(p, g) <= M.mpjpe(p, g) + 1e-9
    assert M.pa_mpjpe(p, g, scale=False) <= M.mpjpe(p, g) + 1e-9
    # similar poses align exactly
    assert M.pa_mpjpe(apply(g, s, r, t), g) < 1e-8
    # matches an independent SVD implementation frame by frame
    for k in range(3):
        ref = reference_umeyama(p[k].numpy(), g[k].numpy())
        ours = M.procrustes_align(p[k], g[k]).numpy()
        np.testing.assert_allclose(ours, ref, atol=1e-9)


@given(seeds)
def test_rigid_variant_matches_scipy_orthogonal_procrustes(seed):
    p, g = pose(seed), pose(seed + 3)
    pc, gc = p - p.mean(0), g - g.mean(0)
    r, _ = orthogonal_procrustes(pc.numpy(), gc.numpy())
    if np.linalg.det(r) < 0:  # scipy does not correct reflections; compare only proper ones
        return
    ref = pc.numpy() @ r + g.mean(0).numpy()
    np.testing.assert_allclose(M.procrustes_align(p, g, scale=False).numpy(), ref, atol=1e-9)


def test_pa_mpjpe_reflection_is_not_undone():
    g = pose(0)
    mirrored = g * torch.tensor([-1.0, 1.0, 1.0])
    # a proper rotation cannot map a chiral pose to its mirror image
    assert M.pa_mpjpe(mirrored, g) > 10.0
    assert M.umeyama(mirrored, g)[1].det().item() == pytest.approx(1.0)


def test_known_rotation_closed_form():
    # pred = gt rotated by angle a about the centroid: MPJPE = mean 2 r sin(a/2) (r = radius
    # about the axis), PA-MPJPE = 0; rigid umeyama recovers the rotation
    a = math.radians(30.0)
    g = pose(5, (15,))
    g = g - g.mean(0)
    r = torch.tensor(Rotation.from_rotvec([0, a, 0]).as_matrix())
    p = g @ r.mT
    radius = torch.linalg.vector_norm(g[:, [0, 2]], dim=-1)
    expected = (2 * radius * math.sin(a / 2)).mean() * 1000
    assert torch.allclose(M.mpjpe(p, g), expected)
    s, r_est, _ = M.umeyama(g, p, scale=False)
    assert torch.allclose(r_est, r, atol=1e-12) and s == 1
    assert M.pa_mpjpe(p, g) < 1e-9


def test_frame_reference_code_pa_mpjpe_can_exceed_mpjpe():
    """The FRAME reference code applies the transpose of the optimal rotation and no scale.

    The example of docs/metrics.md, with its numbers.
    """
    g = 0.5 * torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=torch.float64)
    r = torch.tensor(Rotation.from_rotvec([0, math.radians(40), 0]).as_matrix())
    p = (g - g.mean(0)) @ r.mT + g.mean(0)

    def frame_style(x, y):
        xc, yc = x - x.mean(0), y - y.mean(0)
        u, _, vt = torch.linalg.svd(yc.T @ xc)
        return xc @ (u @ vt) + y.mean(0)

    assert M.mpjpe(p, g).item() == pytest.approx(195.66, abs=0.01)
    assert M.mpjpe(frame_style(p, g), g).item() == pytest.approx(367.71, abs=0.01)
    assert M.pa_mpjpe(p, g) < 1e-9
    p2 = 1.2 * p
    assert M.mpjpe(frame_style(p2, g), g).item() == pytest.approx(410.18, abs=0.01)
    assert M.pa_mpjpe(p2, g) < 1e-9
    assert M.pa_mpjpe(p2, g, scale=False).item() == pytest.approx(73.01, abs=0.01)


@given(seeds, st.floats(0.01, 0.5))
def test_pck_range_and_threshold(seed, thr):
    p, g = pose(seed, (5, 15)), pose(seed + 2, (5, 15))
    v = M.pck(p, g, threshold=thr)
    assert 0 <= v <= 100
    e = torch.linalg.vector_norm(p - g, dim=-1)
    assert torch.allclose(v, (e < thr).double().mean() * 100)
    assert M.pck(g, g) == 100


@given(seeds)
def test_pck_auc_matches_threshold_loop(seed):
    p, g = pose(seed, (6, 15)), pose(seed + 4, (6, 15))
    g = p + (g - p) * 0.2
    loop = torch.stack(
        [
            M.pck(p, g, threshold=t) if t > 0 else torch.tensor(0.0, dtype=torch.float64)
            for t in np.linspace(0, 0.15, 31)
        ]
    ).mean()
    assert torch.allclose(M.pck_auc(p, g), loop, atol=1e-9)
    assert 0 <= M.pck_auc(p, g) <= 100


@given(seeds, st.sampled_from(["mpjpe", "pa_mpjpe", "pck", "pck_auc"]))
def test_batch_layout_independent(seed, name):
    f = getattr(M, name)
    p, g = pose(seed, (2, 3, 4, 15)), pose(seed + 9, (2, 3, 4, 15))
    full = f(p, g)
    flat = f(p.reshape(-1, 15, 3), g.reshape(-1, 15, 3))
    assert torch.allclose(full, flat)
    assert torch.allclose(
        f(p, g, reduction="none").reshape(-1, 15),
        f(p.reshape(-1, 15, 3), g.reshape(-1, 15, 3), reduction="none"),
    )


def test_float32_close_to_float64():
    p, g = pose(1, (8, 15)), pose(2, (8, 15))
    for f in (M.mpjpe, M.pa_mpjpe):
        assert torch.allclose(f(p.float(), g.float()).double(), f(p, g), rtol=1e-4)


def test_gradcheck_mpjpe_pa_mpjpe():
    p = pose(3, (2, 6)).requires_grad_()
    g = pose(4, (2, 6))
    assert torch.autograd.gradcheck(lambda x: M.mpjpe(x, g), (p,))
    assert torch.autograd.gradcheck(lambda x: M.pa_mpjpe(x, g), (p,))
    assert torch.autograd.gradcheck(lambda x: M.pa_mpjpe(x, g, scale=False), (p,))
    gg = g.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda x, y: M.pa_mpjpe(x, y, reduction="none"), (p, gg))


def test_degenerate_inputs_give_finite_values_and_gradients():
    g = pose(6, (15,))
    line = torch.linspace(0, 1, 15, dtype=torch.float64)[:, None] * torch.tensor([1.0, 2.0, 0.5])
    cases = [line.clone(), torch.zeros(15, 3, dtype=torch.float64), g.clone()]
    for p in cases:
        p.requires_grad_()
        v = M.pa_mpjpe(p, g)
        v.backward()
        assert torch.isfinite(v) and torch.isfinite(p.grad).all()
    p = g.clone().requires_grad_()
    M.mpjpe(p, g).backward()  # zero error: zero, not NaN, gradient
    assert torch.equal(p.grad, torch.zeros_like(p))


def test_bad_input_errors():
    g = pose(0, (4, 15))
    with pytest.raises(ValueError, match="same shape"):
        M.mpjpe(g[:, :14], g)
    with pytest.raises(ValueError, match=r"pred: expected shape \(\.\.\., \*, 3\)"):
        M.mpjpe(g[..., :2], g[..., :2])
    bad = g.clone()
    bad[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="pred: contains NaN"):
        M.pa_mpjpe(bad, g)
    with pytest.raises(ValueError, match="reduction"):
        M.mpjpe(g, g, reduction="sum")
    with pytest.raises(TypeError, match="pred"):
        M.mpjpe(torch.zeros(4, 15, 3, dtype=torch.int64), g)
