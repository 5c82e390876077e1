"""The rig frames of a head-mounted stereo camera: L, R (cameras), M (middle) and F (floor).

* :mod:`~egogeom.frames.floor`: the middle frame M of two cameras and the floor frame F of a pose;
* :mod:`~egogeom.frames.history`: camera poses over time and a prediction history in the latest F;
* :mod:`~egogeom.frames.rig_frame`: the frame a model works in (L, M or F) and the transforms
  between it and the cameras, from the tracked device pose;
* :mod:`~egogeom.frames.rig`: :class:`EgoRig`, a rig as one object.

``docs/frames.md`` has the definitions, a figure and a worked example.
"""

from egogeom.frames.floor import DEFAULT_CONE_DEG, UpLike, floor_frame, middle_frame, resolve_up
from egogeom.frames.history import (
    AlignedHistory,
    align_to_latest_floor,
    camera_poses,
    floor_camera_transforms,
)
from egogeom.frames.rig import EgoRig
from egogeom.frames.rig_frame import (
    RIG_FRAMES,
    RigFrame,
    T_frame_left,
    check_rig_frame,
    frame_to_views,
    tracked_left,
)

__all__ = [
    "UpLike",
    "DEFAULT_CONE_DEG",
    "resolve_up",
    "middle_frame",
    "floor_frame",
    "camera_poses",
    "floor_camera_transforms",
    "AlignedHistory",
    "align_to_latest_floor",
    "EgoRig",
    "RigFrame",
    "RIG_FRAMES",
    "check_rig_frame",
    "tracked_left",
    "T_frame_left",
    "frame_to_views",
]
