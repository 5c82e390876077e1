"""The synthetic egocentric data generator (needs the extra: ``pip install -e ".[synth]"``).

Importing this package is light (torch and numpy only); trimesh, pytorch-kinematics, embree and
pybullet_data are imported by the functions that need them and fail with an ImportError that
names the extra (:mod:`egogeom.synth.extra`). The modules, bottom up:

* the body: :mod:`~egogeom.synth.actor` (:class:`~egogeom.synth.actor.Actor`: size, proportions,
  colours), :mod:`~egogeom.synth.urdf` (the shipped humanoid URDF, parsed and converted),
  :mod:`~egogeom.synth.humanoid` (link and joint names, one actor's body model),
  :mod:`~egogeom.synth.joints` (its FRAME-69 and Mo2Cap2 joints),
  :mod:`~egogeom.synth.kinematics` (batched FK, :class:`~egogeom.synth.kinematics.HumanoidFK`,
  and leg IK), :mod:`~egogeom.synth.body` (the posed mesh and exact signed distances);
* motion: :mod:`~egogeom.synth.clips` (the 15 DeepMimic clips, resampling),
  :mod:`~egogeom.synth.signals` (smooth noise and ramps), :mod:`~egogeom.synth.motion_augment`
  (time warp, mirror, turns, concatenation, splicing, perturbations),
  :mod:`~egogeom.synth.head_motion`, :mod:`~egogeom.synth.contact` (grounding, planted feet) and
  :mod:`~egogeom.synth.motion` (:func:`~egogeom.synth.motion.make_motion`: one action's motion);
* images: :mod:`~egogeom.synth.rig` (the headset), :mod:`~egogeom.synth.appearance` (outfits),
  :mod:`~egogeom.synth.shapes` (the body's solids for ray casting), :mod:`~egogeom.synth.scene`
  (rooms), :mod:`~egogeom.synth.raycast` (embree scenes), :mod:`~egogeom.synth.camera_rays`
  (the pixels' rays), :mod:`~egogeom.synth.render`, :mod:`~egogeom.synth.visibility`,
  :mod:`~egogeom.synth.tracking` (the headset's own poses);
* the dataset: :mod:`~egogeom.synth.presets`, :mod:`~egogeom.synth.seeds` (random streams),
  :mod:`~egogeom.synth.plan` (actions and shards), :mod:`~egogeom.synth.actor_kit` (per-actor
  render state), :mod:`~egogeom.synth.action` (one action, rendered and written),
  :mod:`~egogeom.synth.workers` (threads and processes) and :mod:`~egogeom.synth.generate`
  (:func:`~egogeom.synth.generate.generate_dataset`: the driver; ``egogeom synth`` is its CLI).
"""

from egogeom.synth.actor import Actor, sample_actor
from egogeom.synth.clips import CLIP_NAMES, Clip, load_clip
from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.motion import Motion, make_motion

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
