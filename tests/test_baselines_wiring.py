"""Baseline presets (egogeom_models.config.baseline_experiment, CLI names) and their rows in
benchmarks/bench_inference.py."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest
import torch

from egogeom_models.config import (
    BASELINE_STAGES,
    baseline_experiment,
    from_dict,
    stereo_preset,
    to_dict,
    train_presets,
)
from egogeom_models.models.egoglass import EgoGlassConfig
from egogeom_models.models.egoposeformer import EgoPoseFormerConfig
from egogeom_models.models.unrealego import UnrealEgoConfig

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_inference.py"


@pytest.mark.parametrize("name", ["tiny", "cpu", "paper"])
def test_baselines_share_frames_data_and_budget(name: str) -> None:
    frame = stereo_preset(name)
    cfgs = baseline_experiment(name, out=Path("/tmp/x"))
    assert tuple(cfgs) == BASELINE_STAGES
    W, H = frame.data.image_size
    for stage, cfg in cfgs.items():
        assert cfg.data.views == ("left", "right")
        assert cfg.data.image_size == frame.data.image_size
        assert cfg.optim == frame.optim and cfg.seed == frame.seed
        assert cfg.out == Path("/tmp/x") / stage
        if stage != "egoposeformer":
            assert tuple(cfg.model.heatmap_size) == (W // 4, H // 4)
        assert from_dict(to_dict(cfg)) == cfg  # serializes through the registry
    assert isinstance(cfgs["egoglass-heatmap"].model, EgoGlassConfig)
    assert isinstance(cfgs["unrealego-lifting"].model, UnrealEgoConfig)
    epf = cfgs["egoposeformer"].model
    assert isinstance(epf, EgoPoseFormerConfig) and epf.frame == "L"
    for m in ("egoglass", "unrealego"):
        hm, lift = cfgs[f"{m}-heatmap"], cfgs[f"{m}-lifting"]
        assert hm.model.stage == "heatmap" and hm.model.heatmap_weights is None
        assert lift.model.stage == "lifting"
        assert lift.model.heatmap_weights == str(hm.out / "checkpoints" / "last.pt")


def test_cli_presets_name_every_baseline_stage_and_refuse_unknown() -> None:
    presets = train_presets()
    for name in ("tiny", "cpu", "paper"):
        for stage in BASELINE_STAGES:
            desc, cfg = presets[f"{name}-{stage}"]
            assert desc.startswith(f"{name}: baseline")
            assert cfg == baseline_experiment(name)[stage]
    assert "tiny-stereo" in presets and "cpu-refiner" in presets  # the old ones are kept
    with pytest.raises(ValueError, match="preset"):
        baseline_experiment("huge")


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(BENCH))


def test_bench_has_the_baseline_rows_after_frame(bench) -> None:
    assert list(bench["ENTRIES"]) == [
        "frame",
        "egowholebody",
        "egoglass",
        "unrealego",
        "egoposeformer",
    ]


@pytest.mark.parametrize("row", ["egoglass", "unrealego", "egoposeformer"])
def test_baseline_rows_take_the_frame_stream_and_give_finite_poses(bench, row: str) -> None:
    dev = torch.device("cpu")
    built = bench["ENTRIES"][row].build("cpu", dev)
    ref = bench["build_frame"]("cpu", dev)
    assert built.params > 0 and len(built.inputs) == len(ref.inputs)
    img, T = built.inputs[0]
    assert img.shape == ref.inputs[0][0].shape == (1, 2, 3, 96, 96)  # the same input size
    with torch.no_grad():
        y = built.module(img, T)
    assert y.shape == (1, 15, 3) and torch.isfinite(y).all()
    r = bench["measure"](built, dev, 3, 1, False, 0)
    assert 0 < r["median_ms"] <= r["p90_ms"]


def test_bench_prints_the_ratio_of_each_baseline_to_frame(bench, capsys) -> None:
    rows = bench["main"](
        [
            "--configs",
            "cpu",
            "--models",
            "frame",
            "egoglass",
            "--compile",
            "off",
            "--steps",
            "2",
            "--warmup",
            "1",
        ]
    )
    assert [r["model"] for r in rows] == ["frame", "egoglass"]
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith("egoglass"))
    ratio = rows[1]["median_ms"] / rows[0]["median_ms"]
    assert f"{ratio:.2f}" in line.split()
