"""The synthetic egocentric data generator (needs the extra: ``pip install -e ".[synth]"``).

Importing this package is light (torch and numpy only); trimesh, pytorch-kinematics, embree and
pybullet_data are imported by the functions that need them and fail with an ImportError that
names the extra.

* :mod:`egogeom.synth.motion` — the 15 DeepMimic clips of ``pybullet_data``, augmentation
  (time warp, mirror, heading, translation, concatenation with blending, head motion) and
  :func:`~egogeom.synth.motion.make_motion` (grounded motion for one actor).
* :mod:`egogeom.synth.humanoid` — :class:`~egogeom.synth.humanoid.Actor`, the shipped humanoid
  URDF converted for pytorch-kinematics, batched FK (:class:`~egogeom.synth.humanoid.HumanoidFK`).
* :mod:`egogeom.synth.joints` — FRAME-69 and Mo2Cap2 joints of the humanoid.
* :mod:`egogeom.synth.body` — :class:`~egogeom.synth.body.Body`, the posed, coloured body mesh.
"""

from egogeom.synth.humanoid import LINK_NAMES, Actor, HumanoidFK, sample_actor
from egogeom.synth.motion import CLIP_NAMES, Clip, Motion, load_clip, make_motion

__all__ = [
    "CLIP_NAMES",
    "LINK_NAMES",
    "Actor",
    "Clip",
    "HumanoidFK",
    "Motion",
    "load_clip",
    "make_motion",
    "sample_actor",
]


def __getattr__(name: str):  # lazy: Body pulls trimesh only when asked for
    if name == "Body":
        from egogeom.synth.body import Body

        return Body
    raise AttributeError(f"module 'egogeom.synth' has no attribute {name!r}")
