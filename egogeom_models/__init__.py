"""Learners of the FRAME paper plugged into the egogeom core.

* ``models`` — EgoWholeBody-style monocular model and the L/M/F refiner (docs/models.md); the FRAME
  stereo backbone, fusion variants, STF and the streaming module (docs/frame.md); the EgoGlass,
  UnrealEgo and EgoPoseFormer-style baselines (docs/baselines_*.md)
* ``nn`` — trunks, heads, FisheyeViT, FPN; ``registry`` — config type -> model
* ``config``, ``training``, ``caching``, ``distributed``, ``cli`` — typed presets, the training loop
  with exact resume, cross-training caching, torchrun, the ``egogeom-models`` command
"""
