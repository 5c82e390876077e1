"""``egogeom convert --from unrealego``: an UnrealEgo tree in the FRAME layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import layout
from egogeom.io.convert._common import middle, name_tree, progress_over, project, safe, write_record
from egogeom.io.writer import write_action, write_sequence_meta

__all__ = ["convert_unrealego"]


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
    tree = name_tree(UNREALEGO16.names, UNREALEGO16.parents)
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {"format": "unrealego", "source": str(src), "actions": {}}
    rigs: dict[str, np.ndarray] = {}
    for m in progress_over(motions, "motion", "convert unrealego", progress):
        actor = f"actor{humans.index(m.human):02d}"
        seq = f"{actor}_seq{setups[m.human].index(m.setup) + 1}"
        action = safe("-".join(m.take))
        arrays = ue.read_motion(m, bones, tolerance_m)
        L, R = arrays.T_world_cam["left"], arrays.T_world_cam["right"]
        mid = middle(L, R)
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
    write_record(out, record)
    return record


def _action_record(m: Any, arrays: Any, camera: Any) -> dict[str, Any]:
    """Source folder, frames and the measured disagreement of the stored joints."""
    px = 0.0
    for v in ("left", "right"):
        uv, vis = project(camera, arrays.joints_cam[v])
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
        uv, vis = project(camera, pc)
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
