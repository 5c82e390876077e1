"""Models of ``egogeom_models``; importing this package registers them (see ``registry``)."""

from egogeom_models.models.egowholebody import EgoWholeBody, EgoWholeBodyConfig
from egogeom_models.models.refiner import Refiner, RefinerConfig, frame_from_left

__all__ = ["EgoWholeBody", "EgoWholeBodyConfig", "Refiner", "RefinerConfig", "frame_from_left"]
