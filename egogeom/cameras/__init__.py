"""Camera models behind one interface (:class:`CameraModel`), one file per model.

Models: :class:`KannalaBrandt` (OpenCV fisheye, the FRAME dataset's model; :func:`equidistant`),
:class:`Fisheye624` (Project Aria), :class:`ThinPrismFisheye` (COLMAP's thin-prism fisheye),
:class:`FOV` (Devernay-Faugeras),
:class:`OCam` (Scaramuzza OCamCalib), :class:`DoubleSphere`, :class:`UCM`, :class:`EUCM`,
:class:`Pinhole`. :func:`fit` converts any model to another by least squares; :func:`resect`
fits a lens and its pose to 3D points and their pixels;
:func:`rotate_view` resamples an image into the view of the camera turned about its centre.
:func:`compiled_kernels` runs the Kannala-Brandt kernels compiled (opt-in; :mod:`.compiled`).
"""

from egogeom.cameras.base import CameraModel, DepthKind, camera_from_dict, register_model
from egogeom.cameras.compiled import (
    compiled_kernels,
    compiled_kernels_enabled,
    set_compiled_kernels,
)
from egogeom.cameras.double_sphere import DoubleSphere
from egogeom.cameras.eucm import EUCM
from egogeom.cameras.fisheye624 import Fisheye624
from egogeom.cameras.fit import fit
from egogeom.cameras.fov import FOV
from egogeom.cameras.kannala_brandt import KannalaBrandt, equidistant
from egogeom.cameras.ocam import OCam
from egogeom.cameras.pinhole import Pinhole
from egogeom.cameras.resection import Resection, resect
from egogeom.cameras.rotate_view import roll_rotation, rotate_view, rotated_view_grid
from egogeom.cameras.thin_prism_fisheye import ThinPrismFisheye
from egogeom.cameras.ucm import UCM

__all__ = [
    "CameraModel",
    "DepthKind",
    "DoubleSphere",
    "EUCM",
    "FOV",
    "Fisheye624",
    "KannalaBrandt",
    "OCam",
    "Pinhole",
    "Resection",
    "ThinPrismFisheye",
    "UCM",
    "camera_from_dict",
    "compiled_kernels",
    "compiled_kernels_enabled",
    "equidistant",
    "fit",
    "register_model",
    "resect",
    "roll_rotation",
    "rotate_view",
    "rotated_view_grid",
    "set_compiled_kernels",
]
