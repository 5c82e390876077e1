"""``egogeom convert --from sceneego``: SceneEgo sequences as one-view FRAME-layout data."""

from __future__ import annotations

import re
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

__all__ = ["convert_sceneego", "up_rotation"]

_AXES = {"x": 0, "y": 1, "z": 2}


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
    tree = name_tree(JOINTS.names, JOINTS.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "format": "sceneego", "source": str(src), "tracking": "ground truth", "actions": {}
    }  # fmt: skip
    left = layout.VIEWS[0]
    for folder in progress_over(folders, "sequence", "convert sceneego", progress):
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
        runs = consecutive_runs(data.ext_ids)
        for k, run in enumerate(runs):
            action = safe(folder.name if len(runs) == 1 else f"{folder.name}-{k + 1}")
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
    write_record(out, record)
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
    uv, vis = project(camera, pc)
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
