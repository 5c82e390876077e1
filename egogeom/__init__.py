"""egogeom: geometry for egocentric motion capture from head-mounted fisheye cameras.

Submodules (import what you need; nothing here imports a learner):

* ``cameras`` — fisheye and pinhole models exact past 180 degrees, one interface; model fitting
* ``se3`` — rigid transforms and rotations; ``frames`` — the rig frames L, R, M, F
* ``keypoints`` — 2.5D heatmaps + depth maps to 3D through any camera
* ``skeleton`` — joint sets and conversions; ``metrics`` — MPJPE ... foot sliding, ``Evaluator``
* ``io`` — FRAME-layout reader/writer/checker
* ``synth`` — synthetic egocentric data (extra ``synth``)
* ``viz`` — plots and sample drawings (extra ``viz``)
"""

__version__ = "0.1.0"
