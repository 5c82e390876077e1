"""Camera models behind one interface (:class:`CameraModel`), one file per model."""

from egogeom.cameras.base import CameraModel, DepthKind, camera_from_dict, register_model
from egogeom.cameras.pinhole import Pinhole

__all__ = ["CameraModel", "DepthKind", "Pinhole", "camera_from_dict", "register_model"]
