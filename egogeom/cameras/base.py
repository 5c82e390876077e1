"""The one interface every camera model implements.

A camera is an immutable, batched container of parameter tensors. Scalar parameters have the
camera's ``batch_shape``; vector parameters (distortion coefficients, polynomials) add one
trailing dim. Points ``(..., N, 3)`` and pixels ``(..., N, 2)`` broadcast their leading dims
against ``batch_shape``; the point axis ``N`` never broadcasts against the cameras.

Conventions (see ``docs/conventions.md``):

* camera frame: x right (image column), y down (image row), z forward along the optical axis;
* pixels: OpenCV convention, the centre of pixel (row i, column j) is at (u=j, v=i), so an image
  of width W spans u in [-0.5, W - 0.5];
* ``unproject`` returns **unit rays**, never z = 1 points, so fields of view beyond 180 degrees
  are represented exactly;
* geometric validity is reported through boolean ``valid`` masks, never by silent wrong numbers.
  Invalid entries hold finite placeholder values and carry zero gradients.

Subclasses are frozen dataclasses declaring their parameters as fields; they implement
``_project``, ``_unproject``, ``theta_max`` and ``_affine_pixels``, and inherit the dict round trip.
kornia has classes for two of the models only: :mod:`egogeom.cameras.kornia_interop` converts the
pinhole and Kannala-Brandt cameras (``to_kornia`` / ``from_kornia``).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_batch, check_finite, check_floating, check_trailing

__all__ = ["CameraModel", "FocalIntrinsics", "DepthKind", "register_model", "camera_from_dict"]

DepthKind = Literal["range", "z"]
C = TypeVar("C", bound="CameraModel")

_REGISTRY: dict[str, type[CameraModel]] = {}
_PARAM_NAMES: dict[type, tuple[str, ...]] = {}

# Rays with z below this (relative) are not given a "z" depth: the plane z = const misses them.
_Z_DEPTH_EPS = 1e-6


def register_model(cls: type[C]) -> type[C]:
    """Class decorator: makes a model known to :func:`camera_from_dict` under ``cls.model``."""
    _REGISTRY[cls.model] = cls
    return cls


def camera_from_dict(data: dict[str, Any]) -> CameraModel:
    """Rebuilds any registered camera from :meth:`CameraModel.to_dict` output."""
    if not isinstance(data, dict) or "model" not in data:
        raise ValueError("camera dict: expected a dict with a 'model' key")
    name = data["model"]
    if name not in _REGISTRY:
        raise ValueError(f"camera dict: unknown model {name!r}; known: {sorted(_REGISTRY)}")
    return _REGISTRY[name].from_dict(data)


class CameraModel(ABC):
    """Abstract batched camera model. See the module docstring for the conventions."""

    #: Name used in dicts/JSON, e.g. ``"kannala_brandt"``.
    model: ClassVar[str]
    #: Parameter fields with one trailing dim, mapped to its required length (``None``: any).
    vector_params: ClassVar[dict[str, int | None]] = {}
    #: Parameter fields that are plain Python metadata (image size), not tensors.
    meta_fields: ClassVar[tuple[str, ...]] = ("width", "height")
    #: Cached tensors derived from the parameters in ``_validate_params``, mapped to their number
    #: of trailing (non-batch) dims; batch operations carry them along instead of recomputing.
    derived: ClassVar[dict[str, int]] = {}

    width: int
    height: int

    # ------------------------------------------------------------------ construction
    def __post_init__(self) -> None:
        """Converts every parameter to a tensor of one dtype/device and broadcasts the batch."""
        names = self.param_names()
        raw = {n: getattr(self, n) for n in names}
        # The first floating tensor (or float64 numpy array) decides dtype and device for all.
        ref = next(
            (v for v in raw.values() if isinstance(v, Tensor) and v.is_floating_point()), None
        )
        if ref is None:
            ref = next(
                (
                    torch.as_tensor(v)
                    for v in raw.values()
                    if isinstance(v, np.ndarray) and v.dtype.kind == "f"
                ),
                None,
            )
        dtype = ref.dtype if ref is not None else torch.get_default_dtype()
        device = ref.device if ref is not None else None
        tensors = {
            n: as_tensor(f"{type(self).__name__}.{n}", v, dtype=dtype, device=device)
            for n, v in raw.items()
        }
        batch_shapes = []
        for n, t in tensors.items():
            if n in self.vector_params:
                want = self.vector_params[n]
                if t.ndim == 0 or (want is not None and t.shape[-1] != want):
                    raise ValueError(
                        f"{type(self).__name__}.{n}: expected shape "
                        f"(..., {want if want else '*'}), got {tuple(t.shape)}"
                    )
                batch_shapes.append(t.shape[:-1])
            else:
                batch_shapes.append(t.shape)
        try:
            batch = torch.broadcast_shapes(*batch_shapes)
        except RuntimeError as err:
            shapes = {n: tuple(s) for n, s in zip(tensors, batch_shapes, strict=True)}
            raise ValueError(
                f"{type(self).__name__}: parameter batch shapes do not broadcast: {shapes}"
            ) from err
        for n, t in tensors.items():
            shape = batch + t.shape[-1:] if n in self.vector_params else batch
            object.__setattr__(self, n, t.expand(shape))
        for n in ("width", "height"):
            value = getattr(self, n)
            if isinstance(value, Tensor):
                value = value.item()
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(
                    f"{type(self).__name__}.{n}: expected a positive integer, got {value!r}"
                )
            object.__setattr__(self, n, value)
        self._validate_params()

    def _validate_params(self) -> None:  # noqa: B027 (optional hook)
        """Hook for model-specific parameter checks (e.g. positive focal lengths)."""

    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        """Names of the tensor parameters, in field order (cached per class)."""
        names = _PARAM_NAMES.get(cls)
        if names is None:
            names = tuple(f.name for f in dataclasses.fields(cls) if f.name not in cls.meta_fields)  # type: ignore[arg-type]
            _PARAM_NAMES[cls] = names
        return names

    # ------------------------------------------------------------------ tensor container
    @property
    def batch_shape(self) -> torch.Size:
        """Leading dims of the camera batch (``torch.Size([])`` for a single camera)."""
        first = self.param_names()[0]
        t = getattr(self, first)
        return t.shape[:-1] if first in self.vector_params else t.shape

    @property
    def dtype(self) -> torch.dtype:
        return getattr(self, self.param_names()[0]).dtype

    @property
    def device(self) -> torch.device:
        return getattr(self, self.param_names()[0]).device

    def params(self) -> dict[str, Tensor]:
        """The parameter tensors by name."""
        return {n: getattr(self, n) for n in self.param_names()}

    def replace(self: C, **changes: Any) -> C:
        """A copy with some fields replaced (parameters are re-validated)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def _rebuilt(self: C, op: Callable[[Tensor, int], Tensor]) -> C:
        """A copy whose parameter and derived tensors are ``op(tensor, n_trailing_dims)``.

        For batch-only operations (move, cast, index, unsqueeze) of parameters that were already
        validated: nothing is re-validated and derived caches (e.g. Kannala-Brandt's theta_max and
        inverse table) follow the same operation instead of being recomputed.
        """
        new = object.__new__(type(self))
        for n in self.meta_fields:
            object.__setattr__(new, n, getattr(self, n))
        for n, t in self.params().items():
            object.__setattr__(new, n, op(t, 1 if n in self.vector_params else 0))
        for n, k in self.derived.items():
            object.__setattr__(new, n, op(getattr(self, n), k))
        return new

    def map_tensors(self: C, fn: Callable[[Tensor], Tensor]) -> C:
        """A copy with ``fn`` applied to every parameter and derived tensor.

        For element-wise moves and casts that keep every shape, e.g. the ``fn`` that
        ``nn.Module._apply`` passes when a module holding a camera is moved (nothing is
        re-validated; use :meth:`replace` to change values).
        """
        return self._rebuilt(lambda t, _: fn(t))

    def to(self: C, *args: Any, **kwargs: Any) -> C:
        """Moves/casts every parameter, with the arguments of ``Tensor.to``."""
        out = self._rebuilt(lambda t, _: t.to(*args, **kwargs))
        if not out.dtype.is_floating_point:
            raise TypeError(
                f"{type(self).__name__}.to: camera parameters must stay floating, got {out.dtype}"
            )
        return out

    def __getitem__(self: C, index: Any) -> C:
        """Indexes the camera batch, e.g. ``cams[0]``, ``cams[:, 1]`` or ``cams[..., 0]``."""
        if len(self.batch_shape) == 0:
            raise IndexError(f"{type(self).__name__}: cannot index a single (unbatched) camera")
        nb = len(self.batch_shape)
        lead = index if isinstance(index, tuple) else (index,)
        # Trailing full slices keep vector parameters' own dims out of reach of the index, even
        # when it contains an Ellipsis.
        cam = self._rebuilt(lambda t, k: t[lead + (slice(None),) * k])
        if len(cam.batch_shape) > nb:
            raise IndexError(
                f"{type(self).__name__}: index {index!r} adds batch dims; use unsqueeze"
            )
        return cam

    def unsqueeze(self: C, dim: int) -> C:
        """Inserts a batch dim (negative dims count from the end of ``batch_shape``)."""
        nb = len(self.batch_shape)
        d = dim if dim >= 0 else dim + nb + 1
        if not 0 <= d <= nb:
            raise IndexError(
                f"unsqueeze: dim {dim} out of range for batch_shape {tuple(self.batch_shape)}"
            )
        return self._rebuilt(lambda t, _: t.unsqueeze(d))

    @classmethod
    def stack(cls: type[C], cameras: Sequence[C], dim: int = 0) -> C:
        """Stacks cameras of one model and image size into a batch (new dim ``dim``)."""
        if len(cameras) == 0:
            raise ValueError("stack: expected at least one camera")
        first = cameras[0]
        for c in cameras:
            if type(c) is not type(first):
                raise TypeError(f"stack: cannot mix {type(first).__name__} and {type(c).__name__}")
            if (c.width, c.height) != (first.width, first.height):
                raise ValueError(
                    f"stack: image sizes differ ({first.width}x{first.height} vs "
                    f"{c.width}x{c.height})"
                )
            if c.batch_shape != first.batch_shape:
                raise ValueError(
                    f"stack: batch shapes differ ({tuple(first.batch_shape)} vs "
                    f"{tuple(c.batch_shape)})"
                )
            if (c.dtype, c.device) != (first.dtype, first.device):
                raise ValueError(
                    f"stack: cameras differ in dtype/device ({first.dtype}, {first.device} vs "
                    f"{c.dtype}, {c.device})"
                )
        nb = len(first.batch_shape)
        d = dim if dim >= 0 else dim + nb + 1
        if not 0 <= d <= nb:
            raise IndexError(
                f"stack: dim {dim} out of range for batch_shape {tuple(first.batch_shape)}"
            )
        # Every camera was validated on construction: stack parameters and derived caches as is.
        new = object.__new__(type(first))
        for n in first.meta_fields:
            object.__setattr__(new, n, getattr(first, n))
        for n in (*first.param_names(), *first.derived):
            object.__setattr__(new, n, torch.stack([getattr(c, n) for c in cameras], d))
        return new

    def __repr__(self) -> str:
        shape = tuple(self.batch_shape)
        return (
            f"{type(self).__name__}(batch_shape={shape}, width={self.width}, "
            f"height={self.height}, dtype={self.dtype})"
        )

    # ------------------------------------------------------------------ geometry
    def project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Projects camera-frame points to pixels.

        Args:
            points: ``(..., N, 3)`` points in the camera frame (any distance, any direction).

        Returns:
            uv: ``(..., N, 2)`` pixels; finite everywhere (placeholders where invalid).
            valid: ``(..., N)`` bool, False for points outside the model's field of view, at the
            camera centre, or with a NaN or infinite coordinate (their pixel is 0 and their
            gradient exactly 0). Pixels outside the image rectangle are still valid (see
            ``in_image``).
        """
        p = self._checked_points(points)
        # Every model is central: it projects the direction of a point, not its distance. So the
        # kernels get p / max|p_i| (detached: the derivative of a scale-free map along p is
        # exactly 0), which is exact and keeps their squares from overflowing (|p| ~ 1e155 in
        # float64, 1e20 in float32) or underflowing. where-before-compute: a NaN or infinite
        # point (amax propagates NaN) becomes the camera centre, which every model maps to its
        # invalid placeholder (pixel 0), so no NaN reaches the kernel or autograd.
        scale = p.detach().abs().amax(-1, keepdim=True)
        finite = torch.isfinite(scale)
        scale = torch.where(finite & (scale > 0), scale, 1.0)
        uv, valid = self._project(torch.where(finite, p / scale, 0.0))
        return uv, valid & finite[..., 0]

    def _checked_points(self, points: Tensor) -> Tensor:
        """``points`` validated at the public boundary and cast to the camera's dtype."""
        check_floating("points", points)
        check_trailing("points", points, (None, 3))
        check_batch("project", camera=self.batch_shape, points=points.shape[:-2])
        return points.to(self.dtype)

    def unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        """Back-projects pixels to unit rays in the camera frame.

        Args:
            uv: ``(..., N, 2)`` pixels.

        Returns:
            rays: ``(..., N, 3)`` unit vectors (``(0, 0, 1)`` where invalid).
            valid: ``(..., N)`` bool, False outside the model's image domain (image circle) and
            for NaN or infinite pixels (their gradient is exactly 0).
        """
        q = self._checked_pixels(uv)
        finite = torch.isfinite(q @ q.new_ones(2))
        centre = q.new_tensor(((self.width - 1) / 2, (self.height - 1) / 2))
        q = torch.where(finite[..., None], q, centre)
        rays, valid = self._unproject(q)
        ok = valid & finite & torch.isfinite(rays @ rays.new_ones(3))
        return torch.where(ok[..., None], rays, rays.new_tensor((0.0, 0.0, 1.0))), ok

    def _checked_pixels(self, uv: Tensor) -> Tensor:
        """``uv`` validated at the public boundary and cast to the camera's dtype."""
        check_floating("uv", uv)
        check_trailing("uv", uv, (None, 2))
        check_batch("unproject", camera=self.batch_shape, uv=uv.shape[:-2])
        return uv.to(self.dtype)

    def unproject_depth(
        self, uv: Tensor, depth: Tensor, kind: DepthKind = "range"
    ) -> tuple[Tensor, Tensor]:
        """Back-projects pixels with a depth to 3D points in the camera frame.

        Args:
            uv: ``(..., N, 2)`` pixels.
            depth: ``(..., N)`` depths, broadcast against ``uv``'s leading dims.
            kind: ``"range"``: distance along the ray, valid at every angle (default);
                ``"z"``: the coordinate along the optical axis (the FRAME reference code's
                convention), invalid for rays at or past 90 degrees.

        Returns:
            points: ``(..., N, 3)``; valid: ``(..., N)`` bool.
        """
        check_floating("depth", depth)
        if kind not in ("range", "z"):
            raise ValueError(f"unproject_depth: kind must be 'range' or 'z', got {kind!r}")
        rays, valid = self.unproject(uv)
        # a NaN or infinite depth is an invalid point at the origin (zero gradient), not a leak
        finite_depth = torch.isfinite(depth)
        depth = torch.where(finite_depth, depth, torch.zeros_like(depth))
        # depth is per pixel: its last dim aligns with the point axis N (size N, or 1 to share one
        # depth); a trailing 1 that would add a dim (depth (..., N, 1)) is refused as ambiguous.
        n = rays.shape[-2]
        try:
            torch.broadcast_shapes(depth.shape, rays.shape[:-1])
            ok_shape = (
                depth.ndim == 0
                or depth.shape[-1] == n
                or (depth.shape[-1] == 1 and depth.ndim < rays.ndim)
            )
        except RuntimeError:
            ok_shape = False
        if not ok_shape:
            raise ValueError(
                f"depth: expected shape (..., {n}) broadcastable to the rays' "
                f"{tuple(rays.shape[:-1])}, got {tuple(depth.shape)}"
            )
        depth = depth.to(rays.dtype)
        valid = valid & finite_depth
        if kind == "range":
            return rays * depth[..., None], valid
        z = rays[..., 2]
        ok = z > _Z_DEPTH_EPS
        scale = depth / torch.where(ok, z, torch.ones_like(z))
        return rays * torch.where(ok, scale, torch.zeros_like(scale))[..., None], valid & ok

    @abstractmethod
    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Kernel of :meth:`project` on validated input of the camera's dtype."""

    @abstractmethod
    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        """Kernel of :meth:`unproject` on validated input of the camera's dtype."""

    @property
    @abstractmethod
    def theta_max(self) -> Tensor:
        """``(*batch,)`` largest valid angle between a ray and the optical axis, radians."""

    @property
    def fov(self) -> Tensor:
        """``(*batch,)`` full field of view of the valid image region, radians (2 theta_max)."""
        return 2.0 * self.theta_max

    def in_image(self, uv: Tensor) -> Tensor:
        """``(..., N)`` bool: inside the image rectangle [-0.5, W-0.5] x [-0.5, H-0.5]."""
        check_trailing("uv", uv, (None, 2))
        u, v = uv[..., 0], uv[..., 1]
        return (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)

    def pixel_grid(self) -> Tensor:
        """``(H*W, 2)`` pixel centres (u, v) in row-major order, the camera's dtype/device."""
        v, u = torch.meshgrid(
            torch.arange(self.height, dtype=self.dtype, device=self.device),
            torch.arange(self.width, dtype=self.dtype, device=self.device),
            indexing="ij",
        )
        return torch.stack([u.reshape(-1), v.reshape(-1)], -1)

    def valid_mask(self) -> Tensor:
        """``(*batch, H, W)`` bool image-circle mask: pixel centres that back-project validly."""
        _, valid = self._unproject(self.pixel_grid())
        return valid.reshape(*valid.shape[:-1], self.height, self.width)

    def pixel_rays(self) -> tuple[Tensor, Tensor]:
        """``(*batch, H, W, 3)`` unit rays of every pixel centre and ``(*batch, H, W)`` validity."""
        rays, valid = self._unproject(self.pixel_grid())
        return rays.reshape(*rays.shape[:-2], self.height, self.width, 3), valid.reshape(
            *valid.shape[:-1], self.height, self.width
        )

    # ------------------------------------------------------------------ intrinsics ops
    @abstractmethod
    def _affine_pixels(
        self: C, sx: Tensor, sy: Tensor, ox: Tensor, oy: Tensor, width: int, height: int
    ) -> C:
        """The camera of pixels ``u' = sx u + ox``, ``v' = sy v + oy`` and a new image size."""

    def mirrored(self: C) -> C:
        """The camera of the left-right mirrored image, exact for every model.

        Pixel ``(u, v)`` of this camera's image is pixel ``(W - 1 - u, v)`` of the mirrored
        image, and a point ``(x, y, z)`` of this camera's frame is ``(-x, y, z)`` in the mirrored
        camera's frame: ``mirrored().project(M X) = (W - 1 - u, v)`` with ``M = diag(-1, 1, 1)``
        and ``(u, v) = project(X)``, with the same ``valid``. Mirroring twice gives this camera
        back. A stereo rig's right image mirrored is what a left camera of the mirrored body
        sees (:func:`egogeom.io.mirror_item`).

        Mirroring changes no validity (every derived cache, e.g. Kannala-Brandt's ``theta_max``
        and inverse table, depends only on the radial terms), so the caches are carried over
        instead of recomputed: a per-item augmentation costs microseconds.
        """
        new = self._rebuilt(lambda t, _: t)  # a copy sharing every tensor, not re-validated
        for n, t in self._mirror_changes().items():
            object.__setattr__(new, n, t)
        return new

    def _mirror_changes(self) -> dict[str, Tensor]:
        """The parameters that change under :meth:`mirrored` (see there)."""
        raise NotImplementedError(f"{type(self).__name__}: no mirrored form")

    def scaled(self: C, sx: float, sy: float | None = None) -> C:
        """Multiplies the intrinsics by (sx, sy), as when scaling a K matrix: u' = sx * u.

        This is the plain matrix scaling (FRAME and OpenCV K scaling). For resizing an image with
        the pixel-centre convention use :meth:`resized`. Image size is scaled and rounded.
        """
        sy = sx if sy is None else sy
        _check_positive("scaled: sx", sx)
        _check_positive("scaled: sy", sy)
        return self._affine(
            sx, sy, 0.0, 0.0, max(1, round(self.width * sx)), max(1, round(self.height * sy))
        )

    def resized(self: C, width: int, height: int) -> C:
        """The camera of the image resized to ``width`` x ``height`` (pixel-area resampling).

        Pixel centres map as u' = (u + 0.5) * W'/W - 0.5 (the OpenCV/PIL resize convention).
        """
        _check_size("resized", width, height)
        sx, sy = width / self.width, height / self.height
        return self._affine(sx, sy, 0.5 * sx - 0.5, 0.5 * sy - 0.5, width, height)

    def cropped(self: C, left: int, top: int, width: int, height: int) -> C:
        """The camera of the image crop whose top-left pixel is (row ``top``, column ``left``)."""
        _check_size("cropped", width, height)
        return self._affine(1.0, 1.0, -float(left), -float(top), width, height)

    def normalized(self: C) -> C:
        """FRAME's normalized form: the first row of K divided by W, the second by H.

        The result maps rays to image coordinates in units of the image size (u / W, v / H) and
        has a 1 x 1 "image". ``normalized().scaled(W, H)`` gives the camera back.
        """
        return self._affine(1.0 / self.width, 1.0 / self.height, 0.0, 0.0, 1, 1)

    def _affine(self: C, sx: float, sy: float, ox: float, oy: float, width: int, height: int) -> C:
        t = lambda x: torch.as_tensor(x, dtype=self.dtype, device=self.device)  # noqa: E731
        return self._affine_pixels(t(sx), t(sy), t(ox), t(oy), width, height)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: ``model``, image size and each parameter as (nested) lists."""
        out: dict[str, Any] = {
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "dtype": str(self.dtype).removeprefix("torch."),
        }
        for n, t in self.params().items():
            out[n] = t.detach().cpu().tolist()
        return out

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any], dtype: torch.dtype | None = None) -> C:
        """Inverse of :meth:`to_dict` (dtype: argument, else the dict's ``dtype``, else default)."""
        if data.get("model") != cls.model:
            raise ValueError(
                f"{cls.__name__}.from_dict: expected model {cls.model!r}, got {data.get('model')!r}"
            )
        missing = [n for n in (*cls.param_names(), "width", "height") if n not in data]
        if missing:
            raise ValueError(f"{cls.__name__}.from_dict: missing keys {missing}")
        if dtype is None:
            dtype = _DTYPES.get(data.get("dtype", ""), torch.get_default_dtype())
        name = cls.__name__
        kwargs = {n: as_tensor(f"{name}.{n}", data[n], dtype=dtype) for n in cls.param_names()}
        size = {}
        for n in ("width", "height"):
            v = data[n]
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v != int(v)
            ):
                raise ValueError(f"{name}.{n}: expected a positive integer, got {v!r}")
            size[n] = int(v)
        return cls(**size, **kwargs)


_DTYPES = {
    "float16": torch.float16,
    "bfloat16": torch.bfloat16,
    "float32": torch.float32,
    "float64": torch.float64,
}


class FocalIntrinsics:
    """Mixin for models whose pixels are ``u = fx mx (+ skew my) + cx``, ``v = fy my + cy``.

    An affine pixel map ``u' = sx u + ox`` then acts on the intrinsics alone: fx, cx (and skew)
    scale by sx, cx shifts by ox; the same for fy, cy along v.
    """

    def _check_intrinsics(self) -> None:
        """Every parameter finite, positive focal lengths and, where the model has one, a
        ``theta_limit`` in (0, pi]: the checks the focal models share."""
        name = type(self).__name__
        for n, t in self.params().items():  # type: ignore[attr-defined]
            check_finite(f"{name}.{n}", t)
        if not bool((self.fx > 0).all() and (self.fy > 0).all()):  # type: ignore[attr-defined]
            raise ValueError(f"{name}: focal lengths fx, fy must be positive")
        limit = getattr(self, "theta_limit", None)
        if limit is not None and not bool(((limit > 0) & (limit <= math.pi)).all()):
            raise ValueError(
                f"{name}.theta_limit: expected values in (0, pi], got {limit.tolist()}"
            )

    def _affine_pixels(self, sx, sy, ox, oy, width, height):
        changes = {
            "fx": self.fx * sx,
            "fy": self.fy * sy,
            "cx": self.cx * sx + ox,
            "cy": self.cy * sy + oy,
        }
        if "skew" in self.param_names():
            changes["skew"] = self.skew * sx
        return self.replace(width=width, height=height, **changes)

    def _mirror_changes(self):
        # radially symmetric distortion: mx(-x, y) = -mx(x, y), so u' = fx mx - skew my + W-1-cx
        changes = {"cx": (self.width - 1) - self.cx}
        if "skew" in self.param_names():
            changes["skew"] = -self.skew
        return changes


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")


def _check_size(name: str, width: int, height: int) -> None:
    for n, v in (("width", width), ("height", height)):
        if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
            raise ValueError(f"{name}: {n} must be a positive integer, got {v!r}")
