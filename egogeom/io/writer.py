"""Writing the FRAME layout atomically.

A sequence's ``meta`` folder and every action folder are built in a hidden staging folder next
to their final place and moved there with one ``os.replace``: a reader (or a killed generator)
sees an action complete or not at all. JPEG frames are written one file at a time (temp file +
``os.replace``) into the action's staging folder ``actions/.<action>.partial``, which survives a
crash, so a long generation resumes from :meth:`ActionWriter.frames_written`.

Conventions written (the reader and ``egogeom check`` assume the same):

* ``poses/<cam>.npz``, ``on_device_poses/<cam>.npz``: ``T_world_cam`` as ``rotations`` (T,3,3)
  and ``translations`` (T,3), with ``joints3D_cc = inv(T_world_cam) @ joints_3D``;
* ``meta/transforms/<view>_to_egocam_middle.npz``: ``T_middle_<view>``;
* intrinsics ``{"K": 3x3 in pixels, "d": [k1..k4], "width": W, "height": H}`` (the size keys are
  an addition FRAME's loader ignores; ``normalized=True`` writes FRAME's K/W form instead).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import uuid
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.atomic import atomic_write_bytes as _atomic_write_bytes
from egogeom.io import layout
from egogeom.io.files import jpeg_complete, pil_or_error

__all__ = [
    "write_sequence_meta",
    "write_action",
    "write_frames",
    "ActionWriter",
    "atomic_write_bytes",
]

# Rotations further than this from orthonormal (max |R^T R - I|, det) are rejected.
_RIGID_TOL = 1e-4


def _np(name: str, value: Any) -> np.ndarray:
    """Tensors (any device) and array-likes to numpy, keeping the dtype."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    arr = np.asarray(value)
    if arr.dtype == object:
        raise TypeError(f"{name}: expected a numeric array, got objects")
    return arr


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` atomically (:func:`egogeom.atomic.atomic_write_bytes`)."""
    _atomic_write_bytes(path, data)


def _npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    # numpy's stub matches **arrays against the `allow_pickle: bool` keyword newer numpy has;
    # passing allow_pickle explicitly would store it as an array on older numpy.
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    atomic_write_bytes(path, _npz_bytes(**arrays))


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, json.dumps(obj).encode("utf-8"))


def _check_rigid(name: str, T: np.ndarray) -> None:
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{name}: expected shape (..., 4, 4), got {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    R = T[..., :3, :3].astype(np.float64)
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(initial=0.0)
    det = np.linalg.det(R) if R.size else np.ones(1)
    bottom = np.abs(T[..., 3, :] - np.array([0, 0, 0, 1], dtype=T.dtype)).max(initial=0.0)
    if err > _RIGID_TOL or (det <= 0).any() or bottom > 0:
        raise ValueError(
            f"{name}: not a rigid transform (max |R^T R - I| = {err:.2e}, last row must be 0 0 0 1)"
        )


def _pose_arrays(name: str, T: Any, n: int | None) -> dict[str, np.ndarray]:
    T = _np(name, T)
    want = (4, 4) if n is None else (n, 4, 4)
    if T.shape != want:
        raise ValueError(f"{name}: expected shape {want}, got {T.shape}")
    _check_rigid(name, T)
    return {
        "rotations": np.ascontiguousarray(T[..., :3, :3]),
        "translations": np.ascontiguousarray(T[..., :3, 3]),
    }


def _replace_dir(staging: Path, final: Path, overwrite: bool) -> None:
    """Moves a finished staging folder into place; an old folder is moved aside first."""
    if final.exists():
        if not overwrite:
            shutil.rmtree(staging, ignore_errors=True)
            raise FileExistsError(f"{final}: already exists (pass overwrite=True)")
        old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(final, old)
        os.replace(staging, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staging, final)


# ---------------------------------------------------------------------------------- meta
def _camera_dict_json(view: str, cam: Any) -> dict[str, Any] | None:
    """An egogeom camera (or camera dict) of a model other than Kannala-Brandt as its
    ``to_dict()`` JSON, in float64; None for Kannala-Brandt (FRAME's K + d form)."""
    from egogeom.cameras.base import CameraModel, camera_from_dict
    from egogeom.cameras.kannala_brandt import KannalaBrandt

    if isinstance(cam, Mapping) and "model" in cam:
        cam = camera_from_dict(dict(cam))
    if not isinstance(cam, CameraModel) or isinstance(cam, KannalaBrandt):
        return None
    if tuple(cam.batch_shape) != ():
        raise ValueError(
            f"cameras[{view!r}]: expected one camera, got batch {tuple(cam.batch_shape)}"
        )
    import torch

    return cam.to(torch.float64).to_dict()


def _intrinsics_json(view: str, cam: Any, normalized: bool) -> dict[str, Any]:
    model = _camera_dict_json(view, cam)
    if model is not None:
        return model
    if isinstance(cam, Mapping):
        K, d, W, H = cam["K"], cam["d"], cam["width"], cam["height"]
    else:  # an egogeom camera (KannalaBrandt) or reader.Intrinsics
        K, d, W, H = cam.K, cam.d, cam.width, cam.height
    K = _np(f"cameras[{view!r}].K", K).astype(np.float64)
    d = _np(f"cameras[{view!r}].d", d).astype(np.float64).reshape(-1)
    if K.shape != (3, 3):
        raise ValueError(f"cameras[{view!r}].K: expected shape (3, 3) (one camera), got {K.shape}")
    if d.shape != (4,):
        raise ValueError(f"cameras[{view!r}].d: expected 4 coefficients k1..k4, got {d.shape}")
    W, H = int(W), int(H)
    if normalized:
        K = np.diag([1.0 / W, 1.0 / H, 1.0]) @ K
    return {"K": K.tolist(), "d": d.tolist(), "width": W, "height": H}


def _stored_views(views: Sequence[str]) -> tuple[str, ...]:
    """Full view names in layout order: both views or the left one alone."""
    full = tuple(layout.view_name(v) for v in views)
    if full not in (layout.VIEWS, layout.VIEWS[:1]):
        raise ValueError(
            f"views: expected {layout.VIEWS} or {layout.VIEWS[:1]}, got {tuple(views)}"
        )
    return full


def _by_view(name: str, value: Any, views: Sequence[str]) -> dict[str, Any]:
    """A mapping keyed by (short or full) view names, or a sequence in ``views`` order."""
    if isinstance(value, Mapping):
        out = {layout.view_name(k): v for k, v in value.items()}
    else:
        seq = list(value)
        if len(seq) != len(views):
            raise ValueError(
                f"{name}: expected {len(views)} entries (one per view), got {len(seq)}"
            )
        out = dict(zip(views, seq, strict=True))
    missing = [v for v in views if v not in out]
    if missing:
        raise ValueError(f"{name}: missing view(s) {missing}")
    return out


def write_sequence_meta(
    root: Path | str,
    sequence: str,
    cameras: Mapping[str, Any] | Sequence[Any],
    T_middle_cams: Mapping[str, Any] | Sequence[Any],
    index_tree: Sequence[Sequence[Any]],
    *,
    views: Sequence[str] = layout.VIEWS,
    normalized: bool = False,
    overwrite: bool = False,
) -> Path:
    """Writes ``<sequence>/meta`` (intrinsics, rig transforms, skeleton) atomically.

    Args:
        cameras: per view a Kannala-Brandt camera (``.K`` (3,3), ``.d`` (4,), ``width``,
            ``height``) or a dict with those keys (FRAME's form), or any other egogeom camera
            (written as its ``to_dict()`` JSON); a mapping by view or a sequence in ``views``
            order.
        T_middle_cams: per view ``(4, 4)`` ``T_middle_<view>`` (view points -> middle frame).
        index_tree: ``[[parent|None, joint], ...]`` (joint names or indices), written verbatim.
        views: the views the sequence stores: both (a stereo rig) or ``("left",)`` for a
            one-camera recording, whose middle frame M is the camera itself
            (``T_middle_left = I``).
        normalized: write K in FRAME's normalized form instead of pixels.

    Returns:
        The ``meta`` folder.
    """
    views = _stored_views(views)
    cams = _by_view("cameras", cameras, views)
    rig = _by_view("T_middle_cams", T_middle_cams, views)
    if len(views) == 1 and not np.allclose(
        _np("T_middle_cams", rig[views[0]]), np.eye(4), atol=1e-9
    ):
        raise ValueError("T_middle_cams: a one-view sequence's middle frame is its camera (I)")
    tree = [list(r) for r in index_tree]
    if not tree or any(len(r) != 2 for r in tree):
        raise ValueError("index_tree: expected a non-empty list of [parent|None, joint] pairs")
    final = layout.meta_dir(root, sequence)
    final.parent.mkdir(parents=True, exist_ok=True)
    staging = final.with_name(f".meta.partial-{uuid.uuid4().hex[:8]}")
    try:
        for v in views:
            _write_json(
                staging / "intrinsics" / f"{v}.json", _intrinsics_json(v, cams[v], normalized)
            )
            T = _pose_arrays(f"T_middle_cams[{v!r}]", rig[v], None)
            _write_npz(staging / "transforms" / f"{v}_to_{layout.MIDDLE}.npz", **T)
        _write_json(staging / "skeleton" / "index_tree.json", tree)
        _replace_dir(staging, final, overwrite)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return final


# ---------------------------------------------------------------------------------- actions
def _jpeg_bytes(image: np.ndarray, quality: int) -> bytes:
    Image = pil_or_error()
    buf = io.BytesIO()
    Image.fromarray(image, mode="RGB").save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _as_image(name: str, image: Any) -> np.ndarray:
    img = _np(name, image)
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
        img = np.moveaxis(img, 0, -1)  # (3, H, W) tensors
    if img.ndim != 3 or img.shape[-1] != 3:
        raise ValueError(f"{name}: expected an (H, W, 3) RGB image, got {img.shape}")
    if img.dtype != np.uint8:
        raise TypeError(f"{name}: expected uint8 pixels, got {img.dtype}")
    return np.ascontiguousarray(img)


class ActionWriter:
    """Builds one action folder in ``actions/.<action>.partial`` and publishes it atomically.

    Usage::

        w = ActionWriter(root, "actor00_seq1", "walk")
        w.write_frames(w.frames_written(), frames)   # resumable: (left, right) uint8 per frame
        w.finish(joints_3d=..., joints_2d=..., joints_cam=..., masks=...,
                 poses=..., on_device_poses=...)
    """

    def __init__(
        self,
        root: Path | str,
        sequence: str,
        action: str,
        *,
        views: Sequence[str] = layout.VIEWS,
        jpeg_quality: int = 95,
        overwrite: bool = False,
    ) -> None:
        layout.check_name("action", action)
        if layout.is_hidden(action):  # readers skip hidden folders; the writer stages in them
            raise ValueError(f"action: {action!r} is hidden: readers would never list it")
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality: expected 1..100, got {jpeg_quality}")
        self.final = layout.action_dir(root, sequence, action)
        self.staging = self.final.with_name(f".{action}.partial")
        self.views = _stored_views(views)
        self.quality = int(jpeg_quality)
        self.overwrite = overwrite
        if self.final.exists() and not overwrite:
            raise FileExistsError(f"{self.final}: already exists (pass overwrite=True)")
        self.staging.mkdir(parents=True, exist_ok=True)

    def frames_written(self) -> int:
        """Number of leading frames whose JPEGs exist, complete, for every view (where to
        resume). A staged frame cut short (:func:`~egogeom.io.files.jpeg_complete` fails) ends
        the count, so a resumed run writes it again instead of publishing it."""
        n = 0
        while all(jpeg_complete(layout.frame_path(self.staging, v, n)) for v in self.views):
            n += 1
        return n

    def write_frames(self, start: int, frames: Iterable[Sequence[Any]]) -> int:
        """Writes frames ``start, start+1, ...``; each item: one (H, W, 3) uint8 image per view.

        Returns the index after the last frame written.
        """
        i = int(start)
        for item in frames:
            imgs = list(item)
            if len(imgs) != len(self.views):
                raise ValueError(
                    f"frame {i}: expected {len(self.views)} images (one per view), got {len(imgs)}"
                )
            for v, img in zip(self.views, imgs, strict=True):
                arr = _as_image(f"frame {i} {v}", img)
                atomic_write_bytes(
                    layout.frame_path(self.staging, v, i), _jpeg_bytes(arr, self.quality)
                )
            i += 1
        return i

    def finish(
        self,
        *,
        joints_3d: Any,
        joints_2d: Mapping[str, Any] | Any,
        joints_cam: Mapping[str, Any] | Any,
        masks: Mapping[str, Any] | Any,
        poses: Mapping[str, Any],
        on_device_poses: Mapping[str, Any],
        require_images: bool | None = None,
    ) -> Path:
        """Writes the arrays and ``n_frames.txt`` and moves the action into place.

        Args:
            joints_3d: ``(T, J, 3)`` world joints.
            joints_2d / joints_cam / masks: per view ``(T, J, 2)`` / ``(T, J, 3)`` / ``(T, J)``, a
                mapping by view or one array with a view axis ``(T, V, J, ...)``.
            poses / on_device_poses: per camera (``egocam_left``, ``egocam_right`` and
                ``egocam_middle``; the GT middle may be omitted) ``(T, 4, 4)`` ``T_world_cam``.
            require_images: check that every frame has its JPEGs (default: when any exist).
        """
        j3d = _np("joints_3d", joints_3d)
        if j3d.ndim != 3 or j3d.shape[-1] != 3:
            raise ValueError(f"joints_3d: expected shape (T, J, 3), got {j3d.shape}")
        n, J = j3d.shape[:2]
        per_view: dict[str, dict[str, np.ndarray]] = {}
        for name, value, tail in (
            ("joints_2d", joints_2d, (2,)),
            ("joints_cam", joints_cam, (3,)),
            ("masks", masks, ()),
        ):
            if not isinstance(value, Mapping):
                arr = _np(name, value)
                if arr.ndim < 3 or arr.shape[1] != len(self.views):
                    raise ValueError(
                        f"{name}: expected a mapping by view or shape "
                        f"(T, V={len(self.views)}, J, ...), got {arr.shape}"
                    )
                value = {v: arr[:, k] for k, v in enumerate(self.views)}
            by_view = _by_view(name, value, self.views)
            for v in self.views:
                arr = _np(f"{name}[{v!r}]", by_view[v])
                if arr.shape != (n, J, *tail):
                    raise ValueError(
                        f"{name}[{v!r}]: expected shape {(n, J, *tail)}, got {arr.shape}"
                    )
                per_view.setdefault(v, {})[name] = arr
        gt = {layout.view_name(k): v for k, v in poses.items()}
        vr = {layout.view_name(k): v for k, v in on_device_poses.items()}
        for label, table, need in (
            ("poses", gt, self.views),
            ("on_device_poses", vr, (*self.views, layout.MIDDLE)),
        ):
            missing = [c for c in need if c not in table]
            if missing:
                raise ValueError(f"{label}: missing camera(s) {missing}")
        n_imgs = self.frames_written()
        if require_images is None:
            require_images = n_imgs > 0
        if require_images and n_imgs < n:
            missing_frame = layout.frame_path(self.staging, self.views[0], n_imgs)
            raise ValueError(
                f"images: {n_imgs} of {n} frames written (first missing: {missing_frame.name})"
            )

        s = self.staging
        _write_npz(layout.joints_3d_path(s), translations=j3d)
        for v in self.views:
            a = per_view[v]
            _write_npz(
                layout.joints_view_path(s, v),
                joints2D=a["joints_2d"],
                joints3D_cc=a["joints_cam"],
                masks=a["masks"],
            )
        for cam, T in gt.items():
            _write_npz(layout.pose_path(s, cam), **_pose_arrays(f"poses[{cam!r}]", T, n))
        for cam, T in vr.items():
            _write_npz(
                layout.on_device_pose_path(s, cam),
                **_pose_arrays(f"on_device_poses[{cam!r}]", T, n),
            )
        for tmp in s.rglob(".*.tmp"):  # temp files of a writer killed mid-file
            tmp.unlink()
        # n_frames.txt last: its presence inside the staging folder marks the arrays complete.
        atomic_write_bytes(layout.n_frames_path(s), f"{n}\n".encode())
        _replace_dir(s, self.final, self.overwrite)
        return self.final

    def abort(self) -> None:
        """Deletes the staging folder (frames written so far are lost)."""
        shutil.rmtree(self.staging, ignore_errors=True)


def write_frames(
    root: Path | str,
    sequence: str,
    action: str,
    start: int,
    frames: Iterable[Sequence[Any]],
    *,
    views: Sequence[str] = layout.VIEWS,
    jpeg_quality: int = 95,
) -> int:
    """Appends JPEG frames to an action's staging folder (see :class:`ActionWriter`).

    Returns the index after the last frame written; finish the action with :func:`write_action`
    (``images=None`` keeps the staged frames) or :meth:`ActionWriter.finish`.
    """
    w = ActionWriter(root, sequence, action, views=views, jpeg_quality=jpeg_quality, overwrite=True)
    return w.write_frames(start, frames)


def write_action(
    root: Path | str,
    sequence: str,
    action: str,
    *,
    joints_3d: Any,
    joints_2d: Mapping[str, Any] | Any,
    joints_cam: Mapping[str, Any] | Any,
    masks: Mapping[str, Any] | Any,
    poses: Mapping[str, Any],
    on_device_poses: Mapping[str, Any],
    images: Iterable[Sequence[Any]] | None = None,
    views: Sequence[str] = layout.VIEWS,
    jpeg_quality: int = 95,
    overwrite: bool = False,
) -> Path:
    """Writes a whole action folder atomically (arguments as in :meth:`ActionWriter.finish`).

    Args:
        images: an iterable of per-frame ``(left, right)`` (H, W, 3) uint8 images, or None (no
            images, or the frames already staged by :func:`write_frames`).

    Returns:
        The action folder.
    """
    w = ActionWriter(
        root, sequence, action, views=views, jpeg_quality=jpeg_quality, overwrite=overwrite
    )
    try:
        if images is not None:
            w.write_frames(0, images)
        return w.finish(
            joints_3d=joints_3d,
            joints_2d=joints_2d,
            joints_cam=joints_cam,
            masks=masks,
            poses=poses,
            on_device_poses=on_device_poses,
        )
    except (ValueError, TypeError):
        # Bad input: nothing half-written may remain; frames staged earlier by write_frames stay
        # only when this call did not bring images itself.
        if images is not None:
            w.abort()
        raise
