"""benchmarks/bench_inference.py: the row registry, the streaming inputs, the timing of a step
(numbers, not speed), a failing compile reported in its row instead of raising, each row's check
against its batched model, and ``--quick`` end to end for every row."""

from __future__ import annotations

import dataclasses
import runpy
from pathlib import Path

import pytest
import torch
from torch import nn

from egogeom_models.models import FRAME, EgoWholeBody, FRAMEConfig
from egogeom_models.models.streaming_step import streaming_step

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_inference.py"


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(BENCH))


def test_registry_has_frame_and_egowholebody_and_refuses_duplicates(bench) -> None:
    entries = bench["ENTRIES"]
    assert list(entries)[:2] == ["frame", "egowholebody"]
    with pytest.raises(ValueError, match="already registered"):
        bench["register_entry"](bench["BenchEntry"]("frame", lambda c, d: None))


def test_stream_is_batch_one_stereo_with_rigid_poses(bench) -> None:
    steps = bench["stream"](3, (32, 16), torch.device("cpu"))
    img, T = steps[2]
    assert img.shape == (1, 2, 3, 16, 32) and img.dtype == torch.uint8
    R = T[0, :3, :3]
    torch.testing.assert_close(R @ R.T, torch.eye(3), atol=1e-6, rtol=0)
    assert not torch.equal(steps[0][1], steps[2][1])  # the head moves


def test_measure_gives_ordered_latencies_and_reports_compile_failures(bench) -> None:
    class Step(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lin = nn.Linear(4, 4)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.lin(x)

    built = bench["Built"](Step(), [(torch.randn(1, 4),)], 20)
    r = bench["measure"](built, torch.device("cpu"), 5, 1, False, 0)
    assert 0 < r["median_ms"] <= r["p90_ms"] and r["compile_s"] == 0

    class Broken(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            raise RuntimeError("no kernel for this")

    bad = bench["Built"](Broken(), [(torch.randn(1, 4),)], 0)
    r = bench["measure"](bad, torch.device("cpu"), 5, 1, True, 60)
    assert "error" in r and r["error"].startswith("compile failed")


def test_frame_row_streams_what_the_batched_frame_predicts(bench) -> None:
    """The ``frame`` row's reference is FRAME's own batched forward on the frames streamed so
    far (recomputed here from the model and the row's inputs), and its step matches it."""
    built = bench["build_frame"]("cpu", torch.device("cpu"))
    model = built.module.backbone, built.module.stf
    frame = FRAME(FRAMEConfig(model[0].config, model[1].config))
    frame.backbone, frame.stf = model  # the row's weights
    frame.eval()
    assert built.params == sum(p.numel() for p in frame.parameters()) and len(built.inputs) == 32
    cams, T = bench["rig"]((96, 96), torch.device("cpu"))
    for n, want in enumerate(built.reference):
        batch = {
            "images": torch.stack([x[0] for x in built.inputs[: n + 1]], 1),
            "cameras": cams.unsqueeze(0),
            "T_world_middle_tracked": torch.stack([x[1] for x in built.inputs[: n + 1]], 1),
            "T_middle_cam": T[None],
        }
        torch.testing.assert_close(frame.predict(batch), want, atol=0, rtol=0)
    assert len(built.reference) == bench["CHECK_STEPS"] == 3
    assert not torch.allclose(built.reference[0], built.reference[2])  # the history matters
    with torch.no_grad():
        assert bench["check_against_batched"](built.module, built) < 1e-6
        assert int(built.module.count) == 0  # reset after the check


def test_a_row_whose_step_is_not_its_model_is_flagged(bench) -> None:
    """A step that computes something else (another model's weights) is caught by the check
    and flagged in the table, not timed silently."""
    dev = torch.device("cpu")
    built = bench["build_egowholebody"]("cpu", dev)
    torch.manual_seed(1)
    other = EgoWholeBody(built.module.model.config).eval()
    with torch.no_grad():
        other.head.out.weight.normal_(0, 0.1)  # maps far from the row's model's
    cams, T = bench["rig"]((96, 96), dev)
    wrong = bench["Built"](
        streaming_step(other, cams, T), built.inputs, built.params, built.reference
    )
    r = bench["measure"](wrong, dev, 2, 1, False, 0)
    assert r["max_abs_diff_m"] > 1e-3
    row = {"model": "egowholebody", "config": "cpu", "compile": False, "params": 1, **r}
    assert "MISMATCH" in bench["format_table"]([row])
    good = bench["measure"](built, dev, 2, 1, False, 0)
    assert good["max_abs_diff_m"] < 1e-6
    assert "MISMATCH" not in bench["format_table"]([{**row, **good}])


def quick_rows(bench, configs: list[str], compile_: str) -> list[dict]:
    rows = bench["main"](["--quick", "--configs", *configs, "--compile", compile_])
    modes = {"off": [False], "on": [True]}[compile_]
    names = list(bench["ENTRIES"])
    assert [(r["model"], r["config"], r["compile"]) for r in rows] == [
        (m, c, k) for c in configs for m in names for k in modes
    ]
    for r in rows:
        assert "error" not in r, r
        assert 0 < r["median_ms"] <= r["p90_ms"], r
        # each row's streamed poses are its model's batched predictions on the same frames
        assert r["max_abs_diff_m"] is not None and r["max_abs_diff_m"] < 1e-5, r
    return rows


def test_quick_run_of_every_row_at_the_tiny_and_cpu_sizes(bench, capsys) -> None:
    """``--quick`` end to end (CI): every registered row at ``tiny`` and ``cpu`` (whose first
    stage has the stride-4 skip head), each one checked against its batched model."""
    rows = quick_rows(bench, ["tiny", "cpu"], "off")
    text = capsys.readouterr().out
    assert "MISMATCH" not in text and "10 steps after 3 warm-up" in text
    for r in rows:
        assert f"{r['model']:<14} {r['config']:<6} off" in text


@pytest.mark.slow
def test_quick_run_of_every_row_at_the_paper_size(bench) -> None:
    quick_rows(bench, ["paper"], "off")


@pytest.mark.slow
def test_quick_run_of_every_compiled_row_at_the_tiny_size(bench) -> None:
    rows = quick_rows(bench, ["tiny"], "on")
    assert all(r["compile_s"] > 0 for r in rows)


def test_rows_read_no_weight_files(bench) -> None:
    """Weight files at any depth of a model config are dropped (the rows are untrained)."""
    from egogeom_models.models.egoglass import egoglass_config
    from egogeom_models.models.egoposeformer import egoposeformer_config
    from egogeom_models.nn import TrunkConfig

    strip = bench["without_weight_files"]
    epf = egoposeformer_config("tiny")
    trunk = dataclasses.replace(epf.fpn.trunk, weights="r18.pt")
    deep = dataclasses.replace(epf, fpn=dataclasses.replace(epf.fpn, trunk=trunk))
    assert strip(deep) == epf
    glass = egoglass_config(
        "tiny", heatmap_weights="hm.pt", trunk=TrunkConfig("resnet18", weights="r18.pt")
    )
    out = strip(glass)
    assert out.heatmap_weights is None and out.trunk.weights is None
    assert out.trunk.arch == "resnet18" and out.lifter == glass.lifter
    assert strip(epf) is epf  # nothing to drop: the same object
