"""Settings added to configs after runs exist leave earlier dicts, hashes and identities alone."""

from __future__ import annotations

import dataclasses

from egogeom_models.cache_store import config_hash
from egogeom_models.config import from_dict, to_dict
from egogeom_models.config.presets import stereo_preset
from egogeom_models.fields import OMIT_AT_DEFAULT, added, stable_asdict
from egogeom_models.models import FrameBackboneConfig, STFConfig


def test_added_fields_are_left_out_at_their_default_only() -> None:
    @dataclasses.dataclass
    class Inner:
        x: int = 1
        new: str = added("old")

    @dataclasses.dataclass
    class Outer:
        inner: Inner = dataclasses.field(default_factory=Inner)
        items: tuple[Inner, ...] = (Inner(new="set"),)

    assert stable_asdict(Outer()) == {"inner": {"x": 1}, "items": ({"x": 1, "new": "set"},)}
    assert dataclasses.fields(Inner)[1].metadata[OMIT_AT_DEFAULT] is True


def test_a_config_recorded_before_the_field_existed_reads_back_and_hashes_the_same() -> None:
    cfg = stereo_preset("cpu")
    body = to_dict(cfg)
    for name in ("decoder", "unprojection"):
        assert name not in body["model"]  # at their defaults: the dict of earlier sessions
    assert "stem_width" not in body["model"]["trunk"]
    assert from_dict(body) == cfg
    changed = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, decoder="framevision"))
    body2 = to_dict(changed)
    assert body2["model"]["decoder"] == "framevision" and from_dict(body2) == changed
    assert config_hash(body2) != config_hash(body)


def test_the_reference_settings_are_recorded() -> None:
    stf = to_dict(stereo_preset("paper", "stf"))["model"]
    assert (stf["readout"], stf["floor_offset"]) == ("linear", -0.75)
    assert STFConfig().readout == "residual" and FrameBackboneConfig().decoder == "egogeom"
