"""Training of ``egogeom_models`` learners: the loop, checkpoints, JSONL logs, evaluation."""

from egogeom_models.training.checkpoint import load_checkpoint, save_checkpoint
from egogeom_models.training.evaluate import camera_to_world, evaluate, predict_batches, to_device
from egogeom_models.training.logging import JSONLLogger, read_jsonl
from egogeom_models.training.loop import TrainResult, split_sequences, train

__all__ = [
    "JSONLLogger",
    "TrainResult",
    "camera_to_world",
    "evaluate",
    "load_checkpoint",
    "predict_batches",
    "read_jsonl",
    "save_checkpoint",
    "split_sequences",
    "to_device",
    "train",
]
