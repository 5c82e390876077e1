"""Other projects' calibration and dataset files, read into (and written from) egogeom objects.

* :mod:`~egogeom.io.formats.kalibr`: Kalibr ``camchain.yaml`` (pinhole, pinhole-equidistant,
  double sphere, EUCM, omni) <-> egogeom cameras and the chain's extrinsics.
"""

from egogeom.io.formats.kalibr import (
    KalibrChain,
    camera_from_kalibr,
    camera_to_kalibr,
    read_kalibr_camchain,
    write_kalibr_camchain,
)

__all__ = [
    "KalibrChain",
    "camera_from_kalibr",
    "camera_to_kalibr",
    "read_kalibr_camchain",
    "write_kalibr_camchain",
]
