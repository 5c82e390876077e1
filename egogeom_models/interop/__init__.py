"""Bridges to other projects' models: :mod:`.framevision` reads the FRAME reference
implementation's checkpoints into egogeom_models' own modules (without importing that code)."""
