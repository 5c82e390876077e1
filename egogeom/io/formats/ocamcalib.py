r"""OCamCalib's ``calib_results.txt`` <-> :class:`~egogeom.cameras.OCam`.

The file holds five numeric lines, each after a ``#`` comment: the cam2world polynomial
``ss`` (its length, then ascending coefficients, :math:`a_0 < 0`), the world2cam polynomial
``invpol`` (length, ascending coefficients), the distortion centre as "row" and "column"
*starting from 0* (C convention), the affine terms ``c d e`` and the image size as height and
width. The toolbox's C code projects a point :math:`X` of its camera frame (x along the image
rows, y along the columns, z out of the scene) as

.. math::

    \vartheta = \operatorname{atan}(z / \lVert(x, y)\rVert), \quad
    \rho = \textstyle\sum_i b_i \vartheta^i, \quad
    q = \rho\,(x, y) / \lVert(x, y)\rVert, \quad
    (\text{row}, \text{col}) = [[c, d], [e, 1]]\, q + (x_c, y_c).

:class:`~egogeom.cameras.OCam` uses the library's camera frame instead (x = column, y = row,
z into the scene: a rotation of the toolbox's frame, ``(x, y, z) = (y_t, x_t, -z_t)``) and an
affine of the same form in (column, row) order. In that order the toolbox's affine reads
:math:`[[1, e], [d, c]]`; scaling the sensor plane by :math:`c` brings it to the library's form
exactly, with

.. math::

    c' = 1/c,\; d' = e/c,\; e' = d/c,\quad a'_i = a_i\,c^{1-i},\quad b'_i = c\,b_i,

and the centre (column, row) = (``yc``, ``xc``). Nothing is approximated: the reader's camera
maps every point to the same pixel as the toolbox's own code, and the writer inverts the map.

The file does not store the image circle: ``radius`` (in the scaled sensor plane) defaults to
the distance from the centre to the farthest image corner, so that every pixel unprojects; pass
the circle's radius when it is known.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from egogeom.atomic import atomic_write_text
from egogeom.cameras import OCam

__all__ = ["read_ocamcalib_txt", "write_ocamcalib_txt", "ocam_from_toolbox", "ocam_to_toolbox"]

_COMMENTS = (
    "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). "
    "These are used by cam2world",
    "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in MATLAB). "
    "These are used by world2cam",
    '#center: "row" and "column", starting from 0 (C convention)',
    '#affine parameters "c", "d", "e"',
    '#image size: "height" and "width"',
)


def ocam_from_toolbox(
    ss: list[float],
    invpol: list[float],
    xc_row: float,
    yc_col: float,
    c: float,
    d: float,
    e: float,
    height: int,
    width: int,
    radius: float | None = None,
    dtype: torch.dtype | None = None,
) -> OCam:
    """The :class:`OCam` of the toolbox's parameters (module docstring)."""
    if not c > 0:
        raise ValueError(f"c: the toolbox's affine c must be positive, got {c}")
    if radius is None:
        # the farthest image corner from the centre, in the scaled sensor plane (q' = c q)
        corners = [(-0.5, -0.5), (width - 0.5, -0.5), (-0.5, height - 0.5)]
        corners.append((width - 0.5, height - 0.5))
        det = c - d * e
        far = 0.0
        for u, v in corners:
            du, dv = u - yc_col, v - xc_row  # column, row
            q_row = (dv - d * du) / det  # [[c, d], [e, 1]] q = (row, col) offsets, inverted
            q_col = du - e * q_row
            far = max(far, math.hypot(q_row, q_col))
        radius = c * far
    dt = dtype or torch.get_default_dtype()
    a = [v * c ** (1 - i) for i, v in enumerate(ss)]
    b = [c * v for v in invpol]

    def t(v: object) -> torch.Tensor:
        return torch.tensor(v, dtype=dt)

    return OCam(
        xc=t(yc_col), yc=t(xc_row), c=t(1.0 / c), d=t(e / c), e=t(d / c),
        poly_c2w=t(a), poly_w2c=t(b), radius=t(radius), width=int(width), height=int(height),
    )  # fmt: skip


def ocam_to_toolbox(camera: OCam) -> dict[str, object]:
    """The toolbox's parameters (``ss``, ``invpol``, ``xc`` row, ``yc`` column, ``c``, ``d``,
    ``e``, ``height``, ``width``) of an unbatched :class:`OCam`; inverse of
    :func:`ocam_from_toolbox` (the image-circle radius is not part of the toolbox's file)."""
    if not isinstance(camera, OCam) or tuple(camera.batch_shape) != ():
        raise ValueError("camera: expected one unbatched egogeom OCam")
    p = {n: t.detach().double() for n, t in camera.params().items()}
    c = 1.0 / float(p["c"])
    e = float(p["d"]) * c
    d = float(p["e"]) * c
    ss = [float(v) * c ** (i - 1) for i, v in enumerate(p["poly_c2w"].tolist())]
    invpol = [float(v) / c for v in p["poly_w2c"].tolist()]
    return {
        "ss": ss, "invpol": invpol, "xc": float(p["yc"]), "yc": float(p["xc"]),
        "c": c, "d": d, "e": e, "height": int(camera.height), "width": int(camera.width),
    }  # fmt: skip


def _numbers(path: Path) -> list[list[float]]:
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            rows.append([float(v) for v in line.split()])
        except ValueError as err:
            raise ValueError(f"{path}:{n}: expected numbers, got {line!r}") from err
    return rows


def read_ocamcalib_txt(
    path: Path | str, radius: float | None = None, dtype: torch.dtype | None = None
) -> OCam:
    """Reads a toolbox ``calib_results.txt`` into an :class:`OCam` (errors name the file)."""
    path = Path(path)
    try:
        rows = _numbers(path)
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err}") from err
    if len(rows) != 5:
        raise ValueError(
            f"{path}: expected 5 numeric lines (ss, invpol, centre, affine, size), got {len(rows)}"
        )
    pol, inv, centre, affine, size = rows
    for name, r in (("ss", pol), ("invpol", inv)):
        if not r or not float(r[0]).is_integer() or int(r[0]) != len(r) - 1 or len(r) < 2:
            raise ValueError(
                f"{path}: {name}: the first number must count the coefficients that follow"
            )
    if len(centre) != 2 or len(affine) != 3 or len(size) != 2:
        raise ValueError(f"{path}: centre needs 2 numbers, affine 3, size 2")
    if not all(v.is_integer() and v > 0 for v in size):
        raise ValueError(f"{path}: image size must be two positive integers, got {size}")
    values = pol[1:] + inv[1:] + centre + affine
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{path}: every parameter must be finite")
    try:
        c, d, e = affine
        return ocam_from_toolbox(
            pol[1:], inv[1:], centre[0], centre[1], c, d, e, int(size[0]), int(size[1]),
            radius=radius, dtype=dtype,
        )  # fmt: skip
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def write_ocamcalib_txt(path: Path | str, camera: OCam) -> Path:
    """Writes ``camera`` as a toolbox ``calib_results.txt`` (atomically)."""
    p = ocam_to_toolbox(camera)
    ss, inv = list(p["ss"]), list(p["invpol"])  # type: ignore[call-overload]
    body = [
        f"{len(ss)} " + " ".join(repr(v) for v in ss),
        f"{len(inv)} " + " ".join(repr(v) for v in inv),
        f"{p['xc']!r} {p['yc']!r}",
        f"{p['c']!r} {p['d']!r} {p['e']!r}",
        f"{p['height']} {p['width']}",
    ]
    text = "\n".join(f"{c}\n\n{b}\n" for c, b in zip(_COMMENTS, body, strict=True))
    return atomic_write_text(path, text)
