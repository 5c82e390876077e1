"""Camera models behind one interface (:class:`CameraModel`), one file per model."""

from egogeom.cameras.base import CameraModel, DepthKind, camera_from_dict, register_model
from egogeom.cameras.pinhole import Pinhole

__all__ = ["CameraModel", "DepthKind", "Pinhole", "camera_from_dict", "register_model"]
from egogeom.cameras.kannala_brandt import KannalaBrandt, equidistant  # noqa: E402
__all__ += ["KannalaBrandt", "equidistant"]
from egogeom.cameras.double_sphere import DoubleSphere  # noqa: E402
from egogeom.cameras.eucm import EUCM  # noqa: E402
from egogeom.cameras.ocam import OCam  # noqa: E402
from egogeom.cameras.ucm import UCM  # noqa: E402

__all__ += ["DoubleSphere", "EUCM", "OCam", "UCM"]
from egogeom.cameras.fit import fit  # noqa: E402

__all__ += ["fit"]
