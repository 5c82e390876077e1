"""``egogeom convert``: another dataset's recordings written in the FRAME layout.

Every learner of ``egogeom_models`` reads the FRAME layout (:class:`~egogeom.io.FrameDataset`);
a converted dataset trains unchanged. The converter maps the source's axes and units to this
library's (docs/formats.md), recomputes the camera-frame and 2D joints from the converted world
joints, poses and cameras (so that ``egogeom check`` holds to its tight default tolerances), and
measures how far the source's own camera-frame and 2D joints are from them: an action whose
stored joints disagree beyond a tolerance is refused rather than written with a wrong axis map.

Names: each source character becomes an actor (``actorNN``, in sorted order), each of its
recording set-ups a sequence (``actorNN_seqK``) and each motion an action; ``convert.json`` at
the output root records the mapping and the measured errors. Every sequence's metadata and every
action is written atomically; a rerun skips what is complete (resume).
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.atomic import atomic_write_bytes
from egogeom.io import layout
from egogeom.io.writer import write_action, write_sequence_meta

__all__ = [
    "convert_unrealego",
    "convert_sceneego",
    "convert_egobody3m",
    "up_rotation",
    "FORMATS",
    "add_arguments",
    "run",
]

FORMATS = ("unrealego", "sceneego", "egobody3m")
_AXES = {"x": 0, "y": 1, "z": 2}

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def _safe(name: str) -> str:
    return _SAFE.sub("-", name).strip("-.") or "x"


def _name_tree(names: Sequence[str], parents: Sequence[int]) -> list[list[str | None]]:
    return [[None if p < 0 else names[p], n] for n, p in zip(names, parents, strict=True)]


def _middle(T_left: np.ndarray, T_right: np.ndarray) -> np.ndarray:
    import torch

    from egogeom.frames import middle_frame

    return middle_frame(torch.from_numpy(T_left), torch.from_numpy(T_right)).numpy()


def convert_unrealego(
    src: Path | str,
    out: Path | str,
    calibration: Path | str,
    *,
    tolerance_m: float = 1e-3,
    progress: bool = True,
) -> dict[str, Any]:
    """Converts an UnrealEgo tree (:mod:`egogeom.io.formats.unrealego`) to the FRAME layout.

    Args:
        src: the UnrealEgo root (the folder above the environments, or any sub-folder).
        out: the FRAME-layout root to write (or resume).
        calibration: the OCam calibration JSON of both cameras (``fisheye_calibration_UEP.json``).
        tolerance_m: the largest allowed distance between the stored camera-frame joints and
            the converted ones.

    Returns:
        the ``convert.json`` record: source, per action its source folder, frames and errors.
    """
    import torch

    from egogeom.cameras import OCam
    from egogeom.io.formats import unrealego as ue
    from egogeom.skeleton import UNREALEGO16

    src, out = Path(src), Path(out)
    motions = ue.find_motions(src)
    if not motions:
        raise ValueError(f"src: no UnrealEgo motion (json/frame_<i>.json) under {src}")
    camera = OCam.from_json(Path(calibration), dtype=torch.float64)
    humans = sorted({m.human for m in motions})
    setups: dict[str, list[tuple[str, ...]]] = {}
    for m in motions:
        known = setups.setdefault(m.human, [])
        if m.setup not in known:
            known.append(m.setup)
    assert UNREALEGO16.aliases is not None
    bones = UNREALEGO16.aliases
    tree = _name_tree(UNREALEGO16.names, UNREALEGO16.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {"format": "unrealego", "source": str(src), "actions": {}}
    rigs: dict[str, np.ndarray] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(motions), unit="motion", desc="convert unrealego")
    for m in motions:
        actor = f"actor{humans.index(m.human):02d}"
        seq = f"{actor}_seq{setups[m.human].index(m.setup) + 1}"
        action = _safe("-".join(m.take))
        arrays = ue.read_motion(m, bones, tolerance_m)
        L, R = arrays.T_world_cam["left"], arrays.T_world_cam["right"]
        mid = _middle(L, R)
        inv_mid = np.linalg.inv(mid)
        rig_now = {"left": inv_mid @ L, "right": inv_mid @ R}  # (N, 4, 4) T_middle_cam
        if seq not in rigs:
            rigs[seq] = np.stack([rig_now["left"][0], rig_now["right"][0]])
            if not layout.meta_dir(out, seq).is_dir():
                write_sequence_meta(
                    out,
                    seq,
                    {"left": camera, "right": camera},
                    {"left": rigs[seq][0], "right": rigs[seq][1]},
                    tree,
                )
        drift = max(
            float(np.abs(rig_now[v] - rigs[seq][k]).max()) for k, v in enumerate(("left", "right"))
        )
        if drift > tolerance_m:
            raise ue.ConversionError(
                m.json_path(m.frames[0]),
                f"the two cameras move relative to each other by up to {drift:.3g} "
                f"(tolerance {tolerance_m:g}): not a rigid stereo rig",
            )
        entry = _action_record(m, arrays, camera)
        if not layout.action_dir(out, seq, action).is_dir():
            _write(out, seq, action, arrays, mid, camera, ue.iter_images(m))
        record["actions"][f"{seq}/{action}"] = entry
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(out / "convert.json", text.encode())
    return record


# ---------------------------------------------------------------------------------- SceneEgo
def up_rotation(up: str) -> np.ndarray:
    """``(3, 3)`` the rotation that takes a world whose up axis is ``up`` (``"+z"``, ``"-y"``, ...)
    to this library's y-up world (det +1: the other two axes keep their handedness)."""
    if not (isinstance(up, str) and len(up) == 2 and up[0] in "+-" and up[1] in _AXES):
        raise ValueError(f"up: expected one of +x -x +y -y +z -z, got {up!r}")
    u = np.zeros(3)
    u[_AXES[up[1]]] = 1.0 if up[0] == "+" else -1.0
    a = np.zeros(3)
    a[(_AXES[up[1]] + 1) % 3] = 1.0  # the next axis cyclically becomes x
    return np.stack([a, u, np.cross(a, u)])


def _body_up(joints: np.ndarray) -> str:
    """The world axis nearest to the bodies' mean neck-above-ankles direction (Mo2Cap2 order)."""
    d = joints[:, 0] - joints[:, [9, 13]].mean(1)
    d = d.mean(0) / max(float(np.linalg.norm(d.mean(0))), 1e-12)
    k = int(np.argmax(np.abs(d)))
    if abs(d[k]) < np.cos(np.radians(30.0)):
        raise ValueError(
            f"up: the bodies' neck-above-ankles direction {np.round(d, 3).tolist()} is more than "
            "30 deg from every axis of the mocap frame; pass up='+y' (or the right axis)"
        )
    return ("+" if d[k] > 0 else "-") + "xyz"[k]


def _runs(ids: np.ndarray) -> list[slice]:
    """Runs of consecutive ids (an action is a run of consecutive frames)."""
    cut = np.flatnonzero(np.diff(ids) != 1) + 1
    edges = [0, *cut.tolist(), len(ids)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def convert_sceneego(
    src: Path | str,
    out: Path | str,
    calibration: Path | str,
    *,
    up: str = "auto",
    floor_height: float | None = None,
    tolerance_m: float = 1e-3,
    progress: bool = True,
) -> dict[str, Any]:
    """Converts SceneEgo sequences (:mod:`egogeom.io.formats.sceneego`) to one-view FRAME data.

    SceneEgo's mocap frame is rotated to y up and shifted to put the floor at y = 0. Its up axis
    is ``up`` (``"auto"``: the axis nearest to the bodies' neck-above-ankles direction, refused if
    none is within 30 deg); the floor is ``floor_height`` along up in the source frame (metres;
    ``None``: the lowest toe height seen, the 1st percentile of each frame's lower toe, an
    estimate from the motion). Each source folder is an action of the actor named by the
    folder without its trailing digits (``diogo1``, ``diogo2`` -> one actor); a gap in the
    annotated mocap ids splits it into actions ``<folder>-<k>``. The tracked device pose is the
    ground truth (SceneEgo has no separate tracking); the camera is the middle frame M.

    Returns:
        the ``convert.json`` record: source, the world map, per action its source and frames.
    """
    import torch

    from egogeom.cameras import OCam
    from egogeom.io.files import DatasetError
    from egogeom.io.formats import sceneego as se
    from egogeom.skeleton import MO2CAP2_EGOWHOLEBODY as JOINTS

    src, out = Path(src), Path(out)
    folders = se.find_sequences(src)
    if not folders:
        raise ValueError(f"src: no SceneEgo sequence (a pose pickle beside syn.json) under {src}")
    camera = OCam.from_json(Path(calibration), dtype=torch.float64)
    people = {f: re.sub(r"\d+$", "", f.name) or f.name for f in folders}
    actors = sorted(set(people.values()))
    tree = _name_tree(JOINTS.names, JOINTS.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "format": "sceneego", "source": str(src), "tracking": "ground truth", "actions": {}
    }  # fmt: skip
    left = layout.VIEWS[0]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(folders), unit="sequence", desc="convert sceneego")
    for folder in folders:
        seq_name = f"actor{actors.index(people[folder]):02d}_seq1"
        if not layout.meta_dir(out, seq_name).is_dir():
            write_sequence_meta(
                out, seq_name, {left: camera}, {left: np.eye(4)}, tree, views=(left,)
            )
        data = se.read_sequence(folder, tolerance_m)
        axis = _body_up(data.joints_world) if up == "auto" else up
        C = up_rotation(axis)
        world = data.joints_world @ C.T
        floor = (
            float(np.percentile(world[:, [10, 14], 1].min(1), 1.0))
            if floor_height is None
            else float(floor_height)
        )
        shift = np.array([0.0, floor, 0.0])
        world = world - shift
        T = data.T_world_cam.copy()
        T[:, :3, :3] = C @ T[:, :3, :3]
        T[:, :3, 3] = T[:, :3, 3] @ C.T - shift
        runs = _runs(data.ext_ids)
        for k, run in enumerate(runs):
            action = _safe(folder.name if len(runs) == 1 else f"{folder.name}-{k + 1}")
            rows = range(run.start, run.stop)
            for i in rows:
                if not data.image_path(i).is_file():
                    raise DatasetError(
                        data.image_path(i), "missing file (an annotated frame's image)"
                    )
            if not layout.action_dir(out, seq_name, action).is_dir():
                _write_one_view(out, seq_name, action, world[run], T[run], camera, data, rows)
            record["actions"][f"{seq_name}/{action}"] = {
                "source": str(folder),
                "source_frames": [int(data.ext_ids[run][0]), int(data.ext_ids[run][-1])],
                "images": [data.image_path(run.start).name, data.image_path(run.stop - 1).name],
                "n_frames": run.stop - run.start,
                "up": axis,
                "floor_height_m": floor,
                "pose_error_m": data.pose_error_m,
            }
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(out / "convert.json", text.encode())
    return record


def _write_one_view(
    out: Path,
    seq: str,
    action: str,
    world: np.ndarray,
    T: np.ndarray,
    camera: Any,
    data: Any,
    rows: range,
) -> None:
    from egogeom.io.files import pil_or_error

    Image = pil_or_error()
    R, t = T[:, None, :3, :3], T[:, None, :3, 3]
    pc = np.einsum("nkji,nkj->nki", R, world - t)
    uv, vis = _project(camera, pc)
    left = layout.VIEWS[0]
    poses = {left: T.astype(np.float32), layout.MIDDLE: T.astype(np.float32)}

    def images() -> Any:
        for i in rows:
            with Image.open(data.image_path(i)) as im:
                yield (np.asarray(im.convert("RGB")),)

    write_action(
        out,
        seq,
        action,
        joints_3d=world.astype(np.float32),
        joints_2d={left: np.where(np.isfinite(uv), uv, -1.0).astype(np.float32)},
        joints_cam={left: pc.astype(np.float32)},
        masks={left: vis},
        poses=poses,
        on_device_poses=poses,
        images=images(),
        views=(left,),
    )


# ---------------------------------------------------------------------------------- EgoBody3M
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
    tree = _name_tree(EGOBODY3M26.names, EGOBODY3M26.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "format": "egobody3m", "source": str(src), "cameras": list(cameras),
        "tracking": "the headset pose (ground truth and tracked)", "sequences": {}, "actions": {},
    }  # fmt: skip
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(folders), unit="sequence", desc="convert egobody3m")
    views = layout.VIEWS
    for idx, folder in enumerate(folders):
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
        runs = _runs(data.frames)
        for k, run in enumerate(runs):
            action = folder.name if len(runs) == 1 else f"{folder.name}-{k + 1}"
            action = _safe(action)
            T_dev = data.T_world_device[run]
            poses = {layout.MIDDLE: T_dev}
            joints_cam, joints_2d, masks, px = {}, {}, {}, 0.0
            world = data.joints_world[run]
            for v, c in zip(views, cameras, strict=True):
                T = T_dev @ rig[v]
                poses[v] = T
                pc = np.einsum("nji,nkj->nki", T[:, :3, :3], world - T[:, None, :3, 3])
                uv, vis = _project(cams[v], pc)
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
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(out / "convert.json", text.encode())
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


def _project(camera: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import torch

    uv, valid = camera.project(torch.from_numpy(points))
    inside = camera.in_image(uv)
    return uv.numpy(), (valid & inside).numpy()


def _action_record(m: Any, arrays: Any, camera: Any) -> dict[str, Any]:
    """Source folder, frames and the measured disagreement of the stored joints."""
    px = 0.0
    for v in ("left", "right"):
        uv, vis = _project(camera, arrays.joints_cam[v])
        if vis.any():
            px = max(px, float(np.linalg.norm(uv - arrays.joints_2d[v], axis=-1)[vis].max()))
    return {
        "source": str(m.folder),
        "source_frames": [m.frames[0], m.frames[-1]],
        "n_frames": len(m.frames),
        "pts3d_error_m": arrays.cam_error_m,
        "pts2d_error_px": px,
    }


def _write(
    out: Path, seq: str, action: str, arrays: Any, mid: np.ndarray, camera: Any, images: Any
) -> None:
    joints_cam, joints_2d, masks = {}, {}, {}
    poses = {}
    for v in ("left", "right"):
        T = arrays.T_world_cam[v]
        R, t = T[:, None, :3, :3], T[:, None, :3, 3]
        pc = np.einsum("nkji,nkj->nki", R, arrays.joints_world - t)
        uv, vis = _project(camera, pc)
        joints_cam[v], joints_2d[v], masks[v] = pc, np.where(np.isfinite(uv), uv, -1.0), vis
        poses[layout.view_name(v)] = T
    poses[layout.MIDDLE] = mid
    write_action(
        out,
        seq,
        action,
        joints_3d=arrays.joints_world.astype(np.float32),
        joints_2d={k: a.astype(np.float32) for k, a in joints_2d.items()},
        joints_cam={k: a.astype(np.float32) for k, a in joints_cam.items()},
        masks=masks,
        poses={k: a.astype(np.float32) for k, a in poses.items()},
        on_device_poses={k: a.astype(np.float32) for k, a in poses.items()},
        images=images,
    )


# ---------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--from", dest="fmt", choices=FORMATS, required=True, help="source format")
    parser.add_argument("src", type=Path, help="the source dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="FRAME-layout root to write")
    parser.add_argument(
        "--calibration",
        type=Path,
        help="the source's camera calibration (UnrealEgo: fisheye_calibration_UEP.json; "
        "SceneEgo: fisheye.calibration_05_08.json; EgoBody3M has none: its cameras are fitted)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=1e-3,
        help="largest allowed error of the stored camera-frame joints, metres (default 1e-3)",
    )
    parser.add_argument(
        "--up",
        default="auto",
        help="SceneEgo: the mocap frame's up axis (+x ... -z; default auto: from the bodies)",
    )
    parser.add_argument(
        "--floor-height",
        type=float,
        default=None,
        help="SceneEgo: the floor's height along up in the source frame, metres "
        "(default: the lowest toe height seen)",
    )
    parser.add_argument(
        "--cameras",
        type=int,
        nargs=2,
        default=(0, 3),
        metavar=("LEFT", "RIGHT"),
        help="EgoBody3M: the cameras written as the left and right views (default 0 3: the two "
        "that look down at the body)",
    )
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        help="EgoBody3M: the cameras' image size when the images are absent",
    )
    parser.add_argument(
        "--fit-tolerance",
        type=float,
        default=0.05,
        help="EgoBody3M: largest RMS reprojection error of a fitted camera, px (default 0.05)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.fmt in ("unrealego", "sceneego") and args.calibration is None:
        raise ValueError(f"--calibration: required for --from {args.fmt}")
    if args.fmt == "egobody3m":
        record = convert_egobody3m(
            args.src,
            args.out,
            cameras=tuple(args.cameras),
            image_size=tuple(args.image_size) if args.image_size else None,
            tolerance_px=args.fit_tolerance,
            progress=not args.no_progress,
        )
    elif args.fmt == "unrealego":
        record = convert_unrealego(
            args.src,
            args.out,
            args.calibration,
            tolerance_m=args.tolerance,
            progress=not args.no_progress,
        )
    else:
        record = convert_sceneego(
            args.src,
            args.out,
            args.calibration,
            up=args.up,
            floor_height=args.floor_height,
            tolerance_m=args.tolerance,
            progress=not args.no_progress,
        )
    acts = record["actions"].values()
    frames = sum(a["n_frames"] for a in acts)
    summary = f"{args.out}: {len(record['actions'])} actions, {frames} frames from {args.fmt}"
    if args.fmt == "unrealego":
        worst3 = max((a["pts3d_error_m"] for a in acts), default=0.0)
        worst2 = max((a["pts2d_error_px"] for a in acts), default=0.0)
        summary += (
            f"; stored camera-frame joints within {worst3:.2g} m, stored 2D joints within "
            f"{worst2:.3g} px of the converted ones"
        )
    elif args.fmt == "egobody3m":
        fits = [c["rms_px"] for q in record["sequences"].values() for c in q["cameras"].values()]
        worst2 = max((a["pts2d_error_px"] for a in acts), default=0.0)
        summary += (
            f"; cameras fitted to {max(fits):.2g} px RMS, stored 2D joints within {worst2:.3g} px "
            "of the converted ones"
        )
    else:
        worst = max((a["pose_error_m"] for a in acts), default=0.0)
        ups = sorted({a["up"] for a in acts})
        summary += f"; up {'/'.join(ups)}, camera poses within {worst:.2g} m of the joints"
    print(summary + " (convert.json)")
    return 0
