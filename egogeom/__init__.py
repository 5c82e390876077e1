"""egogeom: geometry for egocentric motion capture from head-mounted fisheye cameras.

Submodules: ``cameras`` (fisheye and pinhole models past 180 degrees), ``se3`` (rigid transforms),
``frames`` (the rig frames L, R, M, F), ``keypoints`` (2.5D heatmaps to 3D).
"""

__version__ = "0.1.0"
