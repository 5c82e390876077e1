"""What the viewer shows of one action, computed once without any GUI: the ground truth, the rig
frames over time, the prediction sources with their per-frame errors, floor penetration and foot
contact, and each fisheye view with the projected skeletons drawn on it.

Everything is in the world frame (y up, floor y = 0; docs/conventions.md). Rig frames per frame
``t``: L and R are the ground-truth camera poses ``T_world_cam``, M the ground-truth middle
frame, F its floor frame (:func:`egogeom.frames.floor_frame`); the tracked (on-device) M is kept
beside the ground truth so that the tracking error can be drawn. Highlights use the metrics' own
definitions: a joint penetrates where :func:`egogeom.metrics.floor.penetration` is positive, and
a foot joint is in contact at frame ``t`` when :func:`egogeom.metrics.temporal.foot_contact`
holds for the pair ``(t - 1, t)`` or ``(t, t + 1)`` (the samples foot sliding is measured on).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom import se3
from egogeom.frames import floor_frame
from egogeom.io import FrameReader, layout
from egogeom.io.files import pil_or_error
from egogeom.metrics.floor import penetration
from egogeom.metrics.position import mpjpe
from egogeom.metrics.temporal import foot_contact
from egogeom.skeleton import JointSet, conversion_indices
from egogeom.viz.predictions import PredictionSource
from egogeom.viz.sample import body_bones

__all__ = [
    "Track",
    "ActionScene",
    "pick_action",
    "load_action_scene",
    "contact_per_frame",
    "draw_projections",
]

#: Short names of the rig frames (docs/frames.md) -> what they are built from.
RIG_FRAMES = ("L", "R", "M", "F")


@dataclass(frozen=True)
class Track:
    """A skeleton over the action: the ground truth or one prediction source.

    Attributes:
        name: ``"ground truth"`` or the source's name.
        joints: ``(T, J, 3)`` world positions (NaN rows: no prediction at that frame).
        jointset: the J joints' names and parents.
        colour: RGB 0-255, the skeleton's colour in 3D and in the views.
        bones: ``(child, parent)`` index pairs that are drawn (no fingers).
        penetrating: ``(T, J)`` joints below the floor.
        contact: ``(T, J)`` foot joints in contact (other joints False).
        mpjpe: ``(T,)`` MPJPE in mm against the ground truth on the source's joints (NaN where no
            prediction; zeros for the ground truth itself).
    """

    name: str
    joints: np.ndarray
    jointset: JointSet
    colour: tuple[int, int, int]
    bones: list[tuple[int, int]]
    penetrating: np.ndarray
    contact: np.ndarray
    mpjpe: np.ndarray

    @property
    def predicted(self) -> np.ndarray:
        """``(T,)`` frames with joints."""
        return np.isfinite(self.joints).all((-1, -2))


@dataclass(frozen=True)
class ActionScene:
    """One action of a FRAME-layout dataset, ready to draw.

    Attributes:
        frames: ``{"L", "R", "M", "F"} -> (T, 4, 4)`` ground-truth ``T_world_frame``.
        tracked: ``{"L", "R", "M"} -> (T, 4, 4)`` on-device (tracked) poses.
        cameras: view (``egocam_left``, ``egocam_right``) -> its float64 egogeom camera.
        image_size: view -> ``(width, height)`` in pixels.
        tracks: the ground truth first, then each prediction source.
        images: ``images(t) -> (V, H, W, 3)`` uint8 frames of both views (grey when the
            dataset stores none).
    """

    root: Path
    sequence: str
    action: str
    n_frames: int
    frames: dict[str, np.ndarray]
    tracked: dict[str, np.ndarray]
    cameras: dict[str, Any]
    image_size: dict[str, tuple[int, int]]
    tracks: list[Track]
    images: Callable[[int], np.ndarray]

    @property
    def ground_truth(self) -> Track:
        return self.tracks[0]


#: Colours of the ground truth and of up to seven sources (cycled beyond).
GT_COLOUR = (40, 160, 60)
SOURCE_COLOURS = (
    (220, 60, 50),
    (40, 110, 220),
    (230, 150, 20),
    (150, 60, 200),
    (20, 170, 180),
    (200, 70, 150),
    (110, 110, 110),
)


def _choose(kind: str, value: str | None, available: Sequence[str], where: str) -> str:
    if not available:
        raise ValueError(f"{kind}: none found in {where}")
    if value is None:
        return available[0]
    if value not in available:
        raise ValueError(f"{kind}: {value!r} not found in {where}; available: {list(available)}")
    return value


def pick_action(reader: FrameReader, sequence: str | None, action: str | None) -> tuple[str, str]:
    """``(sequence, action)``, each defaulting to the first; unknown names list the available."""
    seq = _choose("sequence", sequence, reader.sequences(), str(reader.root))
    act = _choose("action", action, reader.actions(seq), f"{reader.root}/{seq}")
    return seq, act


def contact_per_frame(joints: np.ndarray, feet: Sequence[int]) -> np.ndarray:
    """``(T, J)``: foot joints in contact at each frame (module docstring), for ``joints (T, J,
    3)`` whose NaN rows (frames without a prediction) break contact pairs."""
    T, J = joints.shape[:2]
    out = np.zeros((T, J), dtype=bool)
    idx = np.flatnonzero(np.isfinite(joints).all((-1, -2)))
    if len(idx) < 2 or not feet:
        return out
    foot = [int(f) for f in feet]
    pair = foot_contact(torch.from_numpy(joints[idx]), feet=foot).numpy()  # (n-1, F)
    pair &= (np.diff(idx) == 1)[:, None]
    at = np.zeros((len(idx), len(foot)), dtype=bool)
    at[:-1] |= pair
    at[1:] |= pair
    out[np.ix_(idx, np.asarray(foot, dtype=np.int64))] = at
    return out


def _track(
    name: str,
    joints: np.ndarray,
    js: JointSet,
    colour: tuple[int, int, int],
    gt: np.ndarray,
    gt_set: JointSet,
) -> Track:
    ok = np.isfinite(joints).all((-1, -2))
    try:
        gt_on_js = gt[:, list(conversion_indices(gt_set, js))]
    except ValueError as e:
        raise ValueError(f"{name}: cannot compare with the ground truth: {e}") from e
    error = np.full(len(joints), np.nan)
    if ok.any():
        per_joint = mpjpe(
            torch.from_numpy(joints[ok]), torch.from_numpy(gt_on_js[ok]), reduction="none"
        )
        error[ok] = per_joint.mean(-1).numpy()
    with np.errstate(invalid="ignore"):
        pen = penetration(torch.from_numpy(joints)).numpy() > 0
    return Track(
        name,
        joints,
        js,
        colour,
        body_bones(js.names, js.parents),
        pen,
        contact_per_frame(joints, js.feet),
        error,
    )


def _poses(stored: dict[str, np.ndarray], T_middle_left: np.ndarray) -> dict[str, np.ndarray]:
    """L, R, M from the stored ``T_world_cam`` (M from L and the rig when it is not stored)."""
    left, right = (np.asarray(stored[v], dtype=np.float64) for v in layout.VIEWS)
    mid = stored.get(layout.MIDDLE)
    M = left @ np.linalg.inv(T_middle_left) if mid is None else np.asarray(mid, np.float64)
    return {"L": left, "R": right, "M": M}


def _image_reader(reader: FrameReader, seq: str, act: str, sizes: list[tuple[int, int]]) -> Any:
    folder = layout.action_dir(reader.root, seq, act)
    if layout.frame_path(folder, layout.VIEWS[0], 0).is_file():
        return lambda t: reader.images(seq, act, [t])[0]
    grey = np.stack([np.full((h, w, 3), 96, dtype=np.uint8) for w, h in sizes])
    return lambda t: grey


def load_action_scene(
    root: Path | str,
    sequence: str | None = None,
    action: str | None = None,
    sources: Sequence[PredictionSource] = (),
) -> ActionScene:
    """Reads ``sequence``/``action`` (default: the first ones) and prepares every
    :class:`Track` (module docstring).

    Raises:
        ValueError: an unknown sequence or action (the message lists the available ones), or a
            source whose joints the dataset's skeleton cannot be compared with.
        DatasetError: a missing or malformed file.
    """
    reader = FrameReader(root)
    seq, act = pick_action(reader, sequence, action)
    meta = reader.meta(seq)
    arrays = reader.action(seq, act)
    n = arrays.n_frames
    gt_set = meta.joint_set()
    gt = np.asarray(arrays.joints_3d, dtype=np.float64)
    frames = _poses(arrays.poses, np.asarray(meta.T_middle_cam[layout.VIEWS[0]], np.float64))
    frames["F"] = floor_frame(torch.from_numpy(frames["M"])).numpy()
    tracked = _poses(arrays.on_device_poses, np.asarray(meta.T_middle_cam[layout.VIEWS[0]]))
    tracks = [_track("ground truth", gt, gt_set, GT_COLOUR, gt, gt_set)]
    for k, s in enumerate(sources):
        if s.joints_world.shape[0] != n:
            raise ValueError(f"{s.name}: {s.joints_world.shape[0]} frames, {seq}/{act} has {n}")
        colour = SOURCE_COLOURS[k % len(SOURCE_COLOURS)]
        tracks.append(_track(s.name, s.joints_world, s.joint_set, colour, gt, gt_set))
    sizes = {v: (meta.intrinsics[v].width, meta.intrinsics[v].height) for v in layout.VIEWS}
    return ActionScene(
        root=Path(root),
        sequence=seq,
        action=act,
        n_frames=n,
        frames=frames,
        tracked=tracked,
        cameras={v: meta.intrinsics[v].camera(torch.float64) for v in layout.VIEWS},
        image_size=sizes,
        tracks=tracks,
        images=_image_reader(reader, seq, act, [sizes[v] for v in layout.VIEWS]),
    )


def project_track(scene: ActionScene, track: Track, t: int, view: str) -> np.ndarray:
    """``(J, 2)`` pixels of ``track``'s joints at frame ``t`` in ``view`` through the egogeom
    camera model (exact past 90 degrees), NaN where the model gives no valid projection or the
    frame has no prediction."""
    k = layout.VIEWS.index(view)
    T_cw = se3.inverse(torch.from_numpy(scene.frames[RIG_FRAMES[k]][t]))
    pts = se3.transform_points(T_cw, torch.from_numpy(track.joints[t]))
    uv, valid = scene.cameras[view].project(pts)
    uv = uv.numpy().copy()
    uv[~valid.numpy() | ~np.isfinite(uv).all(-1)] = np.nan
    return uv


def draw_projections(
    scene: ActionScene, image: np.ndarray, t: int, view: str, shown: Sequence[bool] | None = None
) -> np.ndarray:
    """``image (H, W, 3)`` uint8 with every shown track's skeleton at frame ``t`` drawn as
    projected into ``view`` (:func:`project_track`); penetrating joints get a red ring. Returns
    a new ``(H, W, 3)`` uint8 array."""
    Image = pil_or_error()
    from PIL import ImageDraw

    im = Image.fromarray(np.ascontiguousarray(image[..., :3]))
    draw = ImageDraw.Draw(im)
    W, H = im.size
    width = max(1, round(W / 200))
    r = max(1.5, W / 150)
    for k, track in enumerate(scene.tracks):
        if (shown is not None and not shown[k]) or not track.predicted[t]:
            continue
        uv = project_track(scene, track, t, view)
        ok = np.isfinite(uv).all(-1) & (uv[:, 0] > -W) & (uv[:, 0] < 2 * W)
        ok &= (uv[:, 1] > -H) & (uv[:, 1] < 2 * H)  # far off-image points only clutter
        for j, p in track.bones:
            if ok[j] and ok[p]:
                draw.line([tuple(uv[j]), tuple(uv[p])], fill=track.colour, width=width)
        for j in {j for bone in track.bones for j in bone}:
            if not ok[j]:
                continue
            x, y = uv[j]
            draw.ellipse([x - r, y - r, x + r, y + r], fill=track.colour)
            if track.penetrating[t, j]:
                draw.ellipse([x - 2 * r, y - 2 * r, x + 2 * r, y + 2 * r], outline=(255, 0, 0))
    return np.asarray(im)
