"""The compiled camera kernels equal the eager ones (values, validity, every gradient), and a
failed compilation falls back to the eager kernel with a warning, never hiding an input error.

Compiling costs tens of seconds per kernel on 2 cores (torch's disk cache makes reruns cheap),
so these tests compile few signatures: float64, one batch layout each.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from egogeom.cameras import (
    KannalaBrandt,
    compiled_kernels,
    compiled_kernels_enabled,
    set_compiled_kernels,
)
from egogeom.cameras import compiled as compiled_module
from tests.test_cameras_kb_fused import camera, points_at
from tests.test_cameras_ocam import AFFINE, make_ocam

# Slow (make test-all, CI): each kernel and signature compiles cold for 20-50 s on 2 cores.
pytestmark = pytest.mark.slow

F64 = torch.float64
NAMES = ("fx", "fy", "cx", "cy", "skew", "k")


def awkward_points() -> torch.Tensor:
    """(2, 100, 3): past 90 degrees, on the axis, NaN, infinite, huge and tiny points."""
    pts = points_at(200, 170.0, 11).reshape(2, 100, 3)
    pts[0, 0] = torch.tensor([0.0, 0.0, 2.0])
    pts[0, 1] = torch.tensor([0.0, 0.0, -1.0])  # exactly behind: invalid
    pts[1, 0] = torch.tensor([float("nan"), 0.0, 1.0])
    pts[1, 1] = torch.tensor([float("inf"), 1.0, 1.0])
    pts[1, 2] = torch.tensor([1e150, 2e150, -1e150])
    pts[1, 3] = torch.tensor([1e-160, -1e-160, 1e-160])
    return pts


def project_with_grads(cam: KannalaBrandt, pts: torch.Tensor, w: torch.Tensor, grad: bool):
    p = pts.clone().requires_grad_(grad)
    leaves = {n: getattr(cam, n).clone().requires_grad_(grad) for n in NAMES}
    uv, valid = cam.replace(**leaves).project(p)
    if not grad:
        return [uv, valid]
    (uv * w).sum().backward()
    return [uv, valid, p.grad, *(leaves[n].grad for n in NAMES)]


@pytest.mark.parametrize("grad", [False, True], ids=["inference", "with-gradients"])
def test_compiled_project_equals_eager(grad):
    cam = camera(F64, batch=(2,))
    pts = awkward_points()
    w = torch.randn(2, 100, 2, dtype=F64)
    eager = project_with_grads(cam, pts, w, grad)
    with compiled_kernels():
        fast = project_with_grads(cam, pts, w, grad)
    assert torch.equal(eager[1], fast[1])
    for a, b in zip(eager, fast, strict=True):
        if a.dtype != torch.bool:
            assert torch.isfinite(b).all()
            torch.testing.assert_close(b, a, atol=1e-9, rtol=1e-12)


def test_compiled_unproject_equals_eager_with_implicit_gradients():
    cam = camera(F64)
    outside = torch.tensor([[5000.0, 5000.0], [-3000.0, 10.0]], dtype=F64)  # off the circle
    uv = torch.cat([cam.project(points_at(300, 120.0, 4))[0], outside]).requires_grad_()
    k = cam.k.clone().requires_grad_()
    out = []
    for mode in (False, True):
        with compiled_kernels(mode):
            rays, valid = cam.replace(k=k).unproject(uv)
        (g_uv, g_k) = torch.autograd.grad((rays * torch.arange(3.0, dtype=F64)).sum(), (uv, k))
        out.append((rays, valid, g_uv, g_k))
    (r0, v0, gu0, gk0), (r1, v1, gu1, gk1) = out
    assert torch.equal(v0, v1) and v0[:-2].all() and not v0[-2:].any()
    for a, b in ((r0, r1), (gu0, gu1), (gk0, gk1)):
        torch.testing.assert_close(b, a, atol=1e-10, rtol=1e-10)


def test_compiled_ocam_equals_eager():
    cam = make_ocam(AFFINE)
    pts = awkward_points()[0]  # on, behind and past the axis; past the image circle
    uv = torch.cat([cam.project(pts)[0], torch.tensor([[5000.0, 0.0]], dtype=F64)])
    eager = [*cam.project(pts), *cam.unproject(uv)]
    with compiled_kernels():
        fast = [*cam.project(pts), *cam.unproject(uv)]
    assert not eager[1].all() and not eager[3].all()
    for a, b in zip(eager, fast, strict=True):
        if a.dtype == torch.bool:
            assert torch.equal(a, b)
        else:
            torch.testing.assert_close(b, a, atol=1e-9, rtol=1e-12)


def test_a_failed_compilation_warns_and_runs_eagerly(monkeypatch):
    def broken_compile(fn, **kwargs):
        def run(*args, **kw):
            raise RuntimeError("no C++ compiler here")

        return run

    monkeypatch.setattr(torch, "compile", broken_compile)

    @compiled_module.kernel
    def double(x: torch.Tensor) -> torch.Tensor:
        return 2 * x

    x = torch.arange(3.0)
    with compiled_kernels(), pytest.warns(RuntimeWarning, match="no C.. compiler here"):
        assert torch.equal(double(x), 2 * x)
    with compiled_kernels():  # from then on eager, without a new warning
        assert torch.equal(double(x), 2 * x)


def test_an_input_error_is_raised_not_swallowed(monkeypatch):
    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: fn)

    @compiled_module.kernel
    def add(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return a + b

    with compiled_kernels(), pytest.raises(RuntimeError, match="size of tensor"):
        add(torch.ones(2), torch.ones(3))


def test_switch_context_and_environment():
    assert not compiled_kernels_enabled()
    with compiled_kernels():
        assert compiled_kernels_enabled()
        with compiled_kernels(False):
            assert not compiled_kernels_enabled()
        assert compiled_kernels_enabled()
    assert not compiled_kernels_enabled()
    set_compiled_kernels(True)
    try:
        assert compiled_kernels_enabled()
    finally:
        set_compiled_kernels(False)
    code = "import egogeom.cameras as c; print(c.compiled_kernels_enabled())"
    for value, expected in (("1", "True"), ("0", "False"), ("", "False")):
        env = {**os.environ, "EGOGEOM_COMPILE": value}
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        assert out.stdout.strip() == expected
