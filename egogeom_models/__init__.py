"""Learners of the FRAME paper plugged into the egogeom core (see docs/models.md)."""
