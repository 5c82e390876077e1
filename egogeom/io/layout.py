"""Paths and names of the FRAME dataset layout (see ``docs/data.md``).

One place knows where every file lives, so the reader, the writer and ``egogeom check`` cannot
disagree::

    root/<sequence>/meta/intrinsics/<view>.json          {"K": 3x3, "d": [k1..k4]}
    root/<sequence>/meta/skeleton/index_tree.json        [[parent|null, joint], ...]
    root/<sequence>/meta/transforms/<view>_to_egocam_middle.npz   rotations (3,3), translations (3,)
    root/<sequence>/actions/<action>/n_frames.txt
    root/<sequence>/actions/<action>/videos/<view>/frame_00000.jpg
    root/<sequence>/actions/<action>/body_tracking/joints_3D.npz        translations (T, J, 3)
    root/<sequence>/actions/<action>/body_tracking/joints_<view>.npz    joints2D, joints3D_cc, masks
    root/<sequence>/actions/<action>/on_device_poses/<cam>.npz   rotations, translations
    root/<sequence>/actions/<action>/poses/<cam>.npz                    same, ground truth

``<view>`` is ``egocam_left`` or ``egocam_right``; ``<cam>`` adds ``egocam_middle``.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = [
    "VIEWS",
    "VIEW_ALIASES",
    "MIDDLE",
    "JPEG_SUFFIX",
    "view_name",
    "check_name",
    "sequence_dir",
    "meta_dir",
    "intrinsics_path",
    "index_tree_path",
    "transform_path",
    "actions_dir",
    "action_dir",
    "n_frames_path",
    "video_dir",
    "frame_path",
    "joints_3d_path",
    "joints_view_path",
    "pose_path",
    "on_device_pose_path",
    "is_hidden",
    "ACTOR_RE",
]

#: The two body-facing cameras, in the order of the view axis V of every tensor.
VIEWS: tuple[str, str] = ("egocam_left", "egocam_right")
#: Short names accepted wherever a view is named.
VIEW_ALIASES: dict[str, str] = {
    "left": "egocam_left",
    "right": "egocam_right",
    "middle": "egocam_middle",
}
#: The device ("middle") frame M: the average of the two camera frames.
MIDDLE = "egocam_middle"
JPEG_SUFFIX = ".jpg"
#: ``actorNN_seqK`` (an optional prefix such as ``test_`` is kept in the actor id).
ACTOR_RE = re.compile(r"^(?P<actor>.*actor\d+)_seq\d+$")


def view_name(view: str) -> str:
    """``"left"`` -> ``"egocam_left"``; full names pass through."""
    return VIEW_ALIASES.get(view, view)


def check_name(kind: str, name: str) -> str:
    """``name`` if it is one plain folder name, so that ``root / name`` stays inside ``root``.

    Raises:
        TypeError: not a string.
        ValueError: empty, ``.`` or ``..``, or holding a path separator or a NUL (``../x``,
            ``/abs``, ``a/b`` would read or write outside the dataset root).
    """
    if not isinstance(name, str):
        raise TypeError(f"{kind}: expected a str, got {type(name).__name__}")
    if name in ("", ".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ValueError(
            f"{kind}: {name!r} is not a folder name (one path component: no '..', no '/' or "
            "'\\', not empty); it would leave the dataset root"
        )
    return name


def sequence_dir(root: Path | str, sequence: str) -> Path:
    return Path(root) / check_name("sequence", sequence)


def meta_dir(root: Path | str, sequence: str) -> Path:
    return sequence_dir(root, sequence) / "meta"


def intrinsics_path(root: Path | str, sequence: str, view: str) -> Path:
    return meta_dir(root, sequence) / "intrinsics" / f"{view_name(view)}.json"


def index_tree_path(root: Path | str, sequence: str) -> Path:
    return meta_dir(root, sequence) / "skeleton" / "index_tree.json"


def transform_path(root: Path | str, sequence: str, view: str) -> Path:
    """The rig extrinsic ``T_middle_<view>`` (view-camera points -> middle frame)."""
    return meta_dir(root, sequence) / "transforms" / f"{view_name(view)}_to_{MIDDLE}.npz"


def actions_dir(root: Path | str, sequence: str) -> Path:
    return sequence_dir(root, sequence) / "actions"


def action_dir(root: Path | str, sequence: str, action: str) -> Path:
    return actions_dir(root, sequence) / check_name("action", action)


def n_frames_path(action_folder: Path) -> Path:
    return action_folder / "n_frames.txt"


def video_dir(action_folder: Path, view: str) -> Path:
    return action_folder / "videos" / view_name(view)


def frame_path(action_folder: Path, view: str, frame: int) -> Path:
    return video_dir(action_folder, view) / f"frame_{frame:05d}{JPEG_SUFFIX}"


def joints_3d_path(action_folder: Path) -> Path:
    return action_folder / "body_tracking" / "joints_3D.npz"


def joints_view_path(action_folder: Path, view: str) -> Path:
    return action_folder / "body_tracking" / f"joints_{view_name(view)}.npz"


def pose_path(action_folder: Path, cam: str) -> Path:
    """Ground-truth ``T_world_cam`` per frame (rotations (T,3,3), translations (T,3))."""
    return action_folder / "poses" / f"{view_name(cam)}.npz"


def on_device_pose_path(action_folder: Path, cam: str) -> Path:
    """The headset's own (VR SLAM) tracking of ``T_world_cam`` per frame."""
    return action_folder / "on_device_poses" / f"{view_name(cam)}.npz"


def is_hidden(name: str) -> bool:
    """Staging folders of the writer (and dot files) are never sequences or actions."""
    return name.startswith(".") or name.startswith("_")
