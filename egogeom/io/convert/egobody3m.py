"""``egogeom convert --from egobody3m``: EgoBody3M, its cameras fitted, in the FRAME layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import layout
from egogeom.io.convert._common import (
    consecutive_runs,
    name_tree,
    progress_over,
    project,
    safe,
    write_record,
)
from egogeom.io.writer import write_action, write_sequence_meta

__all__ = ["convert_egobody3m"]


def _fit_rig(
    data: Any, cameras: tuple[int, int], size: dict[int, tuple[int, int]], fit_frames: int
) -> dict[int, Any]:
    """Per camera a :class:`~egogeom.cameras.resection.Resection` in the device frame, from up
    to ``fit_frames`` evenly spaced frames' joints in front of it."""
    from egogeom.cameras.resection import resect

    rows = np.unique(
        np.linspace(0, len(data.frames) - 1, min(fit_frames, len(data.frames))).round()
    )
    rows = rows.astype(np.int64)
    T = data.T_world_device[rows]
    local = np.einsum("nji,nkj->nki", T[:, :3, :3], data.joints_world[rows] - T[:, None, :3, 3])
    fits = {}
    for c in cameras:
        front = data.in_front[rows, c]
        if front.sum() < 12:
            raise ValueError(
                f"{data.folder}: camera {c} sees {int(front.sum())} joints in front of it in "
                f"{len(rows)} frames; at least 12 are needed to fit it"
            )
        W, H = size[c]
        fits[c] = resect(
            local[front], data.joints_2d[rows, c][front], width=W, height=H,
            depth=data.depth[rows, c][front],
        )  # fmt: skip
    return fits


def convert_egobody3m(
    src: Path | str,
    out: Path | str,
    *,
    cameras: tuple[int, int] = (0, 3),
    image_size: tuple[int, int] | None = None,
    fit_frames: int = 200,
    tolerance_px: float = 0.05,
    progress: bool = True,
) -> dict[str, Any]:
    """Converts EgoBody3M sequences (:mod:`egogeom.io.formats.egobody3m`) to the FRAME layout.

    EgoBody3M publishes each camera's projections of the joints but no calibration, so each
    sequence's two ``cameras`` (left view, right view; default 0 and 3, the two that look down
    at the body) are fitted first: a Fisheye624 lens and its pose in the device frame from the
    joints and their stored pixels and depths (:func:`~egogeom.cameras.resection.resect`), on up
    to ``fit_frames`` frames. A fit whose reprojection error exceeds ``tolerance_px`` (RMS) is
    refused. The headset pose in OpenCV axes is the rig's middle frame M (``T_world_device``);
    it is both the ground truth and the tracked pose. Each sequence is an actor of its own
    (``actorNN_seq1``, in sorted order of the ids); a gap in the frame numbers splits it into
    actions ``<id>-<k>``. ``image_size`` (w, h) is needed only when the images are absent.

    Returns:
        the ``convert.json`` record: per sequence the fitted cameras' errors, per action its
        source frames and the stored 2D joints' largest distance from the converted ones.
    """
    from egogeom.io.files import DatasetError, jpeg_size
    from egogeom.io.formats import egobody3m as eb
    from egogeom.skeleton import EGOBODY3M26

    src, out = Path(src), Path(out)
    if len(cameras) != 2 or len(set(cameras)) != 2 or not set(cameras) <= set(range(eb.N_CAMERAS)):
        raise ValueError(f"cameras: expected two different cameras of 0..3, got {cameras!r}")
    folders = eb.find_sequences(src)
    if not folders:
        raise ValueError(f"src: no EgoBody3M sequence (frame%04d.json) under {src}")
    tree = name_tree(EGOBODY3M26.names, EGOBODY3M26.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "format": "egobody3m", "source": str(src), "cameras": list(cameras),
        "tracking": "the headset pose (ground truth and tracked)", "sequences": {}, "actions": {},
    }  # fmt: skip
    views = layout.VIEWS
    for idx, folder in enumerate(progress_over(folders, "sequence", "convert egobody3m", progress)):
        seq = f"actor{idx:02d}_seq1"
        data = eb.read_sequence(folder)
        size = {}
        for c in cameras:
            jpg = data.image_path(0, c)
            if jpg.is_file():
                size[c] = jpeg_size(jpg)
            elif image_size is not None:
                size[c] = (int(image_size[0]), int(image_size[1]))
            else:
                raise DatasetError(jpg, "missing file (pass image_size when there are no images)")
        if size[cameras[0]] != size[cameras[1]]:
            raise ValueError(
                f"{folder}: cameras {cameras} have images of different sizes {size}: the two "
                "views of the layout share one size"
            )
        fits = _fit_rig(data, cameras, size, fit_frames)
        for c, f in fits.items():
            if not f.rms_px <= tolerance_px:
                raise DatasetError(
                    folder,
                    f"camera {c}: the fitted Fisheye624 lens reprojects the stored joints with "
                    f"{f.rms_px:.3g} px RMS (tolerance {tolerance_px:g}): not a central "
                    "fisheye of that model",
                )
        rig = {v: np.linalg.inv(fits[c].T_cam_body) for v, c in zip(views, cameras, strict=True)}
        cams = {v: fits[c].camera for v, c in zip(views, cameras, strict=True)}
        if not layout.meta_dir(out, seq).is_dir():
            write_sequence_meta(out, seq, cams, rig, tree)
        record["sequences"][seq] = {
            "source": str(folder),
            "cameras": {
                v: {"source_camera": c, "rms_px": fits[c].rms_px, "max_px": fits[c].max_px,
                    "n_points": fits[c].n_points, "image_size": list(size[c])}
                for v, c in zip(views, cameras, strict=True)
            },
        }  # fmt: skip
        runs = consecutive_runs(data.frames)
        for k, run in enumerate(runs):
            action = folder.name if len(runs) == 1 else f"{folder.name}-{k + 1}"
            action = safe(action)
            T_dev = data.T_world_device[run]
            poses = {layout.MIDDLE: T_dev}
            joints_cam, joints_2d, masks, px = {}, {}, {}, 0.0
            world = data.joints_world[run]
            for v, c in zip(views, cameras, strict=True):
                T = T_dev @ rig[v]
                poses[v] = T
                pc = np.einsum("nji,nkj->nki", T[:, :3, :3], world - T[:, None, :3, 3])
                uv, vis = project(cams[v], pc)
                joints_cam[v], joints_2d[v], masks[v] = pc, np.where(vis[..., None], uv, -1.0), vis
                front = data.in_front[run, c]
                if front.any():
                    stored = data.joints_2d[run, c]
                    px = max(
                        px,
                        float(np.linalg.norm(uv - stored, axis=-1)[front & vis].max(initial=0.0)),
                    )
            if not layout.action_dir(out, seq, action).is_dir():
                write_action(
                    out,
                    seq,
                    action,
                    joints_3d=world.astype(np.float32),
                    joints_2d={v: a.astype(np.float32) for v, a in joints_2d.items()},
                    joints_cam={v: a.astype(np.float32) for v, a in joints_cam.items()},
                    masks=masks,
                    poses={n: a.astype(np.float32) for n, a in poses.items()},
                    on_device_poses={n: a.astype(np.float32) for n, a in poses.items()},
                    images=_egobody3m_images(data, range(run.start, run.stop), cameras),
                )
            record["actions"][f"{seq}/{action}"] = {
                "source": str(folder),
                "source_frames": [int(data.frames[run][0]), int(data.frames[run][-1])],
                "n_frames": run.stop - run.start,
                "pts2d_error_px": px,
            }
    write_record(out, record)
    return record


def _egobody3m_images(data: Any, rows: range, cameras: tuple[int, int]) -> Any:
    """Per frame the two cameras' images, or None when the action has no image file at all (a
    partial set is an error naming the first missing image)."""
    from egogeom.io.files import DatasetError, pil_or_error

    if not any(data.image_path(i, c).is_file() for i in rows for c in cameras):
        return None
    Image = pil_or_error()

    def frames() -> Any:
        for i in rows:
            pair = []
            for c in cameras:
                path = data.image_path(i, c)
                if not path.is_file():
                    raise DatasetError(
                        path, "missing file (the sequence's other frames have images)"
                    )
                with Image.open(path) as im:
                    pair.append(np.asarray(im.convert("RGB")))
            yield tuple(pair)

    return frames()
