"""Per-frame position metrics: MPJPE, PA-MPJPE (Umeyama similarity alignment), 3D-PCK and its AUC.

All functions take ``pred`` and ``gt`` of shape ``(..., J, 3)`` in metres (any leading dims:
batch, time, ...) and reduce over every dim with ``reduction="mean"``, or return per-joint
values ``(..., J)`` with ``reduction="none"``. Results are in the paper's units (mm, %).
"""

from __future__ import annotations

import torch
from torch import Tensor

from egogeom.metrics._common import M_TO_MM, Reduction, check_pair, check_reduction

__all__ = ["joint_errors", "mpjpe", "umeyama", "procrustes_align", "pa_mpjpe", "pck", "pck_auc"]


def joint_errors(pred: Tensor, gt: Tensor) -> Tensor:
    """Euclidean error per joint in metres, ``(..., J, 3) -> (..., J)`` (no validation)."""
    return torch.linalg.vector_norm(pred - gt, dim=-1)


def _reduce(values: Tensor, reduction: Reduction) -> Tensor:
    return values.mean() if reduction == "mean" else values


def mpjpe(
    pred: Tensor, gt: Tensor, *, reduction: Reduction = "mean", validate: bool = True
) -> Tensor:
    """Mean per-joint position error, no alignment, in millimetres.

    ``mean ||pred - gt||`` over joints and all leading dims.

    Args:
        pred, gt: ``(..., J, 3)`` positions in metres.
        reduction: ``"mean"`` (scalar) or ``"none"`` (``(..., J)``).
        validate: check for NaN/inf (one host sync; turn off inside compiled training loops).

    Returns:
        error in mm. Differentiable (zero gradient where ``pred == gt``).
    """
    check_reduction(reduction)
    pred, gt = check_pair(pred, gt, validate=validate)
    return _reduce(joint_errors(pred, gt) * M_TO_MM, reduction)


# ---------------------------------------------------------------------- Procrustes
class _TopEigenvector(torch.autograd.Function):
    """Unit eigenvector of the largest eigenvalue of symmetric ``(..., n, n)`` matrices.

    The backward pass is first-order perturbation theory, ``dv = sum_i v_i (v_i^T dA v) /
    (l_top - l_i)``, with pairs of (numerically) equal eigenvalues dropped instead of dividing
    by zero: where the top eigenvalue is repeated the eigenvector is not unique and its
    gradient is set to zero rather than NaN/inf. (torch's own eigh backward also divides by the
    gaps between the *other* eigenvalues, which gives NaN for poses with symmetric spreads.)
    """

    @staticmethod
    def forward(ctx, a: Tensor) -> Tensor:
        evals, evecs = torch.linalg.eigh(a)
        ctx.save_for_backward(evals, evecs)
        return evecs[..., -1]

    @staticmethod
    def backward(ctx, grad_v: Tensor) -> Tensor:
        evals, evecs = ctx.saved_tensors
        top = evals[..., -1:]
        gap = top - evals  # (..., n); 0 for the top eigenvalue itself
        scale = evals.abs().amax(-1, keepdim=True)
        tol = torch.finfo(evals.dtype).eps ** 0.5 * scale + torch.finfo(evals.dtype).tiny
        ok = gap > tol
        inv_gap = torch.where(
            ok, 1.0 / torch.where(ok, gap, torch.ones_like(gap)), torch.zeros_like(gap)
        )
        coef = (evecs * grad_v.unsqueeze(-1)).sum(-2) * inv_gap  # (..., n): v_i . g / gap_i
        w = evecs @ coef.unsqueeze(-1)  # (..., n, 1)
        v = evecs[..., -1:]  # (..., n, 1) as a column
        g = w @ v.mT
        return 0.5 * (g + g.mT)


def _quat_to_matrix_formula(q):
    """Rotation matrix (9 entries, row-major) of a quaternion (w, x, y, z), homogeneous form."""
    w, x, y, z = q
    return (
        w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
    )  # fmt: skip


def _horn_formula(m):
    """Horn's symmetric 4x4 matrix (row-major 16 entries) from m[a][b] = sum_j x_ja y_jb."""
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = m
    return (
        sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,
        syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,
        szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,
        sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz,
    )  # fmt: skip


def _linear_maps() -> tuple[Tensor, Tensor]:
    """Both formulas as constant matrices: the kernels become two small matmuls (fast, compilable).

    ``horn (9, 16)``: vec(N) = vec(m) @ horn. ``quat (16, 9)``: vec(R) = vec(q q^T) @ quat.
    """
    horn = torch.zeros(9, 16, dtype=torch.float64)
    for k in range(9):
        basis = [[1.0 if 3 * a + b == k else 0.0 for b in range(3)] for a in range(3)]
        horn[k] = torch.tensor(_horn_formula(basis), dtype=torch.float64)
    quat = torch.zeros(4, 4, 9, dtype=torch.float64)
    e = torch.eye(4, dtype=torch.float64)
    for i in range(4):
        quat[i, i] = torch.tensor(_quat_to_matrix_formula(e[i]), dtype=torch.float64)
        for j in range(i + 1, 4):
            both = torch.tensor(_quat_to_matrix_formula(e[i] + e[j]), dtype=torch.float64)
            cross = (
                both - quat[i, i] - torch.tensor(_quat_to_matrix_formula(e[j]), dtype=torch.float64)
            ) / 2
            quat[i, j] = quat[j, i] = cross
    return horn, quat.reshape(16, 9)


_HORN, _QUAT = _linear_maps()


def _quat_to_matrix(q: Tensor) -> Tensor:
    """Unit quaternion ``(..., 4)`` as (w, x, y, z) to a rotation matrix ``(..., 3, 3)``."""
    outer = (q.unsqueeze(-1) * q.unsqueeze(-2)).flatten(-2)
    return (outer @ _QUAT.to(q)).unflatten(-1, (3, 3))


def umeyama(pred: Tensor, gt: Tensor, *, scale: bool = True) -> tuple[Tensor, Tensor, Tensor]:
    """Least-squares similarity (or rigid) transform mapping ``pred`` onto ``gt`` per frame.

    Minimizes ``sum_j ||s R pred_j + t - gt_j||^2`` over ``s > 0`` (1 if ``scale=False``), proper
    rotations ``R`` (det +1: Umeyama's reflection correction) and ``t``. The rotation comes from
    Horn's quaternion form (top eigenvector of a 4x4 symmetric matrix), which is the
    det-corrected SVD solution and has a safe gradient.

    Args:
        pred, gt: ``(..., J, 3)``; no validation here (see :func:`pa_mpjpe`).
        scale: estimate the scale ``s``.

    Returns:
        ``s (...,)``, ``R (..., 3, 3)``, ``t (..., 3)``.

    Degenerate inputs: with all joints collinear (or J < 3) the rotation about that line is
    not determined; one optimal rotation is returned (the aligned error is still the minimum)
    and the gradient through the undetermined part is zero. A ``pred`` collapsed to one point
    gets ``s = 0``.
    """
    mu_p = pred.mean(-2, keepdim=True)
    mu_g = gt.mean(-2, keepdim=True)
    x = pred - mu_p
    y = gt - mu_g
    m = x.mT @ y  # (..., 3, 3), m[a, b] = sum_j x_ja y_jb
    n = (m.flatten(-2) @ _HORN.to(m)).unflatten(-1, (4, 4))
    q = _TopEigenvector.apply(n)
    r = _quat_to_matrix(q)
    if scale:
        num = (r * m.mT).sum((-2, -1))  # tr(R m)
        den = (x * x).sum((-2, -1))
        ok = den > torch.finfo(den.dtype).tiny
        s = torch.where(ok, num / torch.where(ok, den, torch.ones_like(den)), torch.zeros_like(den))
    else:
        s = torch.ones(r.shape[:-2], dtype=r.dtype, device=r.device)
    t = mu_g.squeeze(-2) - s.unsqueeze(-1) * (mu_p @ r.mT).squeeze(-2)
    return s, r, t


def procrustes_align(pred: Tensor, gt: Tensor, *, scale: bool = True) -> Tensor:
    """``pred`` after its optimal per-frame similarity (or rigid) fit onto ``gt``: (..., J, 3)."""
    s, r, t = umeyama(pred, gt, scale=scale)
    return s[..., None, None] * (pred @ r.mT) + t.unsqueeze(-2)


def pa_mpjpe(
    pred: Tensor,
    gt: Tensor,
    *,
    scale: bool = True,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """Procrustes-aligned MPJPE in millimetres.

    Each frame (the last two dims) of ``pred`` is aligned to ``gt`` by :func:`umeyama` (scale,
    rotation with reflection correction, translation; ``scale=False``: rigid), then MPJPE.
    Always ``<= mpjpe`` up to round-off, and invariant to any similarity transform of ``pred``.

    Args:
        pred, gt: ``(..., J, 3)`` in metres.
        scale: similarity (default) or rigid alignment.
        reduction: ``"mean"`` (scalar) or ``"none"`` (``(..., J)``).
        validate: NaN/inf check at the boundary.
    """
    check_reduction(reduction)
    pred, gt = check_pair(pred, gt, validate=validate)
    aligned = procrustes_align(pred, gt, scale=scale)
    return _reduce(joint_errors(aligned, gt) * M_TO_MM, reduction)


# ---------------------------------------------------------------------- PCK
def pck(
    pred: Tensor,
    gt: Tensor,
    *,
    threshold: float = 0.1,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """3D percentage of correct keypoints: share of joints with error ``< threshold`` (m), in %.

    Args:
        pred, gt: ``(..., J, 3)``.
        threshold: distance in metres (paper: 0.1 m = 100 mm).
        reduction: ``"mean"`` (scalar in [0, 100]) or ``"none"`` (``(..., J)`` of 0 or 100).
    """
    check_reduction(reduction)
    pred, gt = check_pair(pred, gt, validate=validate)
    if not threshold > 0:
        raise ValueError(f"threshold: expected a positive distance in metres, got {threshold}")
    correct = (joint_errors(pred, gt) < threshold).to(pred.dtype) * 100.0
    return _reduce(correct, reduction)


def pck_auc(
    pred: Tensor,
    gt: Tensor,
    *,
    max_threshold: float = 0.15,
    steps: int = 31,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """Area under the PCK curve for thresholds ``linspace(0, max_threshold, steps)``, in %.

    The mean of :func:`pck` over thresholds 0, 5, ..., 150 mm by default (the MPI-INF-3DHP
    convention). Computed in closed form per joint: the number of thresholds ``k * d`` above
    the error ``e`` is ``clamp(K - floor(e / d), 0, K + 1)`` for ``K = steps - 1``.

    Returns:
        scalar in [0, 100] (``"mean"``) or ``(..., J)`` per-joint scores (``"none"``).
    """
    check_reduction(reduction)
    pred, gt = check_pair(pred, gt, validate=validate)
    if not max_threshold > 0 or steps < 2:
        raise ValueError(
            f"pck_auc: expected max_threshold > 0 and steps >= 2, got {max_threshold}, {steps}"
        )
    k = steps - 1
    step = max_threshold / k
    err = joint_errors(pred, gt)
    above = (k - torch.floor(err / step)).clamp(0, k + 1)
    return _reduce(above * (100.0 / steps), reduction)
