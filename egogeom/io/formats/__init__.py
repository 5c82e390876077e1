"""Other projects' calibration and dataset files, read into (and written from) egogeom objects.

* :mod:`~egogeom.io.formats.kalibr`: Kalibr ``camchain.yaml`` (pinhole, pinhole-equidistant,
  double sphere, EUCM, omni) <-> egogeom cameras and the chain's extrinsics.
* :mod:`~egogeom.io.formats.colmap`: COLMAP ``cameras.txt`` / ``cameras.bin`` (pinhole,
  OpenCV fisheye, the radial fisheyes, thin-prism fisheyes without their extra terms, EUCM).
* :func:`load_cameras`: any of the files below, the format picked from the file.
* :mod:`~egogeom.io.formats.basalt`: basalt's ``calibration.json`` (pinhole, kb4, ds, eucm,
  ucm) <-> egogeom cameras and the camera-IMU poses.
* :mod:`~egogeom.io.formats.opencv`: OpenCV FileStorage YAML / JSON fisheye calibrations
  (``K``, ``D``) <-> :class:`~egogeom.cameras.KannalaBrandt`.
* :mod:`~egogeom.io.formats.ocamcalib`: the OCamCalib toolbox's ``calib_results.txt`` <->
  :class:`~egogeom.cameras.OCam`, exactly (frame and affine converted).
"""

from egogeom.io.formats.basalt import (
    BasaltCalibration,
    camera_from_basalt,
    camera_to_basalt,
    read_basalt_calibration,
    write_basalt_calibration,
)
from egogeom.io.formats.colmap import (
    COLMAP_MODELS,
    ColmapCamera,
    camera_from_colmap,
    camera_to_colmap,
    read_colmap_cameras,
    write_colmap_cameras,
)
from egogeom.io.formats.kalibr import (
    KalibrChain,
    camera_from_kalibr,
    camera_to_kalibr,
    read_kalibr_camchain,
    write_kalibr_camchain,
)
from egogeom.io.formats.load import load_cameras
from egogeom.io.formats.ocamcalib import (
    ocam_from_toolbox,
    ocam_to_toolbox,
    read_ocamcalib_txt,
    write_ocamcalib_txt,
)
from egogeom.io.formats.opencv import read_opencv_fisheye, write_opencv_fisheye

__all__ = [
    "BasaltCalibration",
    "camera_from_basalt",
    "camera_to_basalt",
    "read_basalt_calibration",
    "write_basalt_calibration",
    "COLMAP_MODELS",
    "ColmapCamera",
    "camera_from_colmap",
    "camera_to_colmap",
    "read_colmap_cameras",
    "write_colmap_cameras",
    "KalibrChain",
    "camera_from_kalibr",
    "camera_to_kalibr",
    "read_kalibr_camchain",
    "write_kalibr_camchain",
    "load_cameras",
    "read_opencv_fisheye",
    "write_opencv_fisheye",
    "ocam_from_toolbox",
    "ocam_to_toolbox",
    "read_ocamcalib_txt",
    "write_ocamcalib_txt",
]
