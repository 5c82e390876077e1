"""A framevision backbone + STF pair as an egogeom_models run folder.

``egogeom-models import framevision --backbone B.ckpt --stf S.ckpt --out RUN`` writes::

    RUN/config.json, RUN/checkpoints/last.pt            FRAME (backbone + STF): evaluate, view,
                                                        FRAME.streaming
    RUN/backbone/config.json, .../checkpoints/last.pt   the backbone alone: evaluate, cache
    RUN/import.json                                     the sources (paths, SHA-256) and settings

Both checkpoints are egogeom_models' own format (``egogeom-models evaluate --checkpoint
RUN/checkpoints/last.pt``); their data config names the dataset to score on (the FRAME layout:
left and right views, the STF's window at 15 Hz, 256 x 256 images by default).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from egogeom.atomic import atomic_write_text
from egogeom_models.config.schema import DataConfig, TrainConfig
from egogeom_models.config.serialize import to_dict
from egogeom_models.interop import framevision as fv
from egogeom_models.models.frame_model.decoder import Unprojection
from egogeom_models.models.frame_model.streaming import FRAME, FRAMEConfig
from egogeom_models.training.checkpoint import save_checkpoint

__all__ = ["ImportedRun", "import_framevision"]

#: The reference's STF rate: every second frame of the 30 fps data.
REFERENCE_UNDERSAMPLE = 2


@dataclasses.dataclass(frozen=True)
class ImportedRun:
    """Paths written by :func:`import_framevision`."""

    frame_checkpoint: Path
    backbone_checkpoint: Path
    record: Path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_run(out: Path, cfg: TrainConfig, model: object, source: dict[str, str]) -> Path:
    config = to_dict(dataclasses.replace(cfg, out=out))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.json", json.dumps(config, indent=2, sort_keys=True) + "\n")
    return save_checkpoint(
        out / "checkpoints" / "last.pt",
        model=model,  # type: ignore[arg-type]
        optimizer=None,
        scheduler=None,
        config=config,
        progress={"epoch": 0, "batch": 0, "global_step": 0},
        extra={"imported_from": source},
    )


def import_framevision(
    backbone: str | Path,
    stf: str | Path,
    out: str | Path,
    data: DataConfig | None = None,
    *,
    unprojection: Unprojection = "fixed_point",
    overwrite: bool = False,
) -> ImportedRun:
    """Writes the run folder of the module docstring.

    Args:
        backbone, stf: framevision checkpoints.
        out: the run folder (refused when it holds a checkpoint, unless ``overwrite``).
        data: the data config to record (views, window and rate are set to the reference's;
            ``None``: :class:`DataConfig` at 256 x 256).
        unprojection: ``"fixed_point"`` (the reference's, its outputs exactly) or ``"exact"``
            (the egogeom camera's inverse).
        overwrite: replace an existing imported or trained run.
    """
    out = Path(out)
    for ckpt in (out / "checkpoints" / "last.pt", out / "backbone" / "checkpoints" / "last.pt"):
        if ckpt.exists() and not overwrite:
            raise FileExistsError(f"import: {ckpt} exists (pass --overwrite to replace it)")
    bb = fv.load_backbone(backbone, unprojection)
    st = fv.load_stf(stf)
    frame = FRAME(FRAMEConfig(backbone=bb.config, stf=st.config))
    frame.backbone.load_state_dict(bb.state_dict())
    frame.stf.load_state_dict(st.state_dict())
    base = data or DataConfig(image_size=(256, 256))
    frame_data = dataclasses.replace(
        base,
        views=("left", "right"),
        window=st.config.window,
        undersample=REFERENCE_UNDERSAMPLE,
        cache_name="frame_backbone",
    )
    bb_data = dataclasses.replace(frame_data, window=1, undersample=1)
    source = {
        "backbone": str(Path(backbone).resolve()),
        "backbone_sha256": _sha256(Path(backbone)),
        "stf": str(Path(stf).resolve()),
        "stf_sha256": _sha256(Path(stf)),
        "unprojection": unprojection,
    }
    bb_ckpt = _write_run(
        out / "backbone", TrainConfig(model=bb.config, data=bb_data), frame.backbone, source
    )
    frame_ckpt = _write_run(out, TrainConfig(model=frame.config, data=frame_data), frame, source)
    record = atomic_write_text(out / "import.json", json.dumps(source, indent=2) + "\n")
    return ImportedRun(frame_ckpt, bb_ckpt, record)
