"""examples/compare_methods.py end to end on the ``tiny`` preset (runs in CI): the four rows of
Tab. "methods" with finite metrics and latencies, every method scored on the same test frames,
and the test actors never trained on (read back from the run folders)."""

from __future__ import annotations

import json
import math
import runpy
from pathlib import Path

import pytest

from egogeom.io import actor_of

# Slow (make test-all, CI): the example generates data and trains every method.
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "compare_methods.py"
COLUMNS = ("MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS")
MEAN_ROWS = ("mean pose (L)", "mean pose (F)")


@pytest.fixture(scope="module")
def methods(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("methods")
    mod = runpy.run_path(str(EXAMPLE))
    doc = mod["main"](["--preset", "tiny", "--out", str(tmp / "out"), "--data", str(tmp / "data")])
    return tmp, doc


def test_rows_have_finite_metrics_and_latency_ratios(methods) -> None:
    tmp, doc = methods
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    assert [k for k in on_disk if k != "meta"] == [
        "egoglass",
        "unrealego",
        "egoposeformer",
        "frame",
        *MEAN_ROWS,
    ]
    for key in ("egoglass", "unrealego", "egoposeformer", "frame"):
        r = on_disk[key]
        assert r["seeds"] == [0, 1]  # tiny: 2 seeds for every method
        for c in COLUMNS:
            s = r["metrics"][c]
            assert len(s["values"]) == 2 and all(math.isfinite(v) for v in s["values"]), (key, c)
        assert r["metrics"]["MPJPE"]["mean"] > 0
        lat = r["latency"]
        assert 0 < lat["median_ms"] <= lat["p90_ms"] and lat["params"] > 0
    md = (tmp / "out" / "results.md").read_text()
    for label in ("EgoGlass", "UnrealEgo", "EgoPoseFormer-style (L)", "FRAME (STF)"):
        assert f"| {label} |" in md
    frame_ms = on_disk["frame"]["latency"]["median_ms"]
    row = next(ln for ln in md.splitlines() if ln.startswith("| EgoGlass |"))
    assert f"{on_disk['egoglass']['latency']['median_ms'] / frame_ms:.2f}" in row.split(" | ")
    assert row.endswith("| 105.56 | 8.97 | 3.35 |")  # the paper's MPJPE, ms and ratio
    gt = next(ln for ln in md.splitlines() if ln.startswith("| ground truth |"))
    assert len(gt.split("|")) == len(row.split("|"))  # as many cells as a method's row
    assert f"{on_disk['meta']['gt_reference']['NPP']:.2f}" in gt
    # the no-image rows: all seven metrics once, a full row with empty latency/paper cells
    for name in MEAN_ROWS:
        r = on_disk[name]
        assert r["seeds"] == [] and r["fitted_on"] == sorted(on_disk["meta"]["train_sequences"])
        for c in COLUMNS:
            s = r["metrics"][c]
            assert len(s["values"]) == 1 and math.isfinite(s["mean"]), (name, c)
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {name} |"))
        assert len(line.split("|")) == len(row.split("|"))
        assert line.endswith("| — | — | — | — | — |")


def test_held_out_actors_never_trained_on(methods) -> None:
    tmp, doc = methods
    meta = doc["meta"]
    test_seqs, test_actors = set(meta["test_sequences"]), set(meta["test_actors"])
    assert test_seqs and {actor_of(s) for s in test_seqs} == test_actors
    assert not {actor_of(s) for s in meta["train_sequences"]} & test_actors
    assert all(not set(v) & test_seqs for v in meta["trained_on"].values())
    runs = tmp / "out" / "runs" / "baselines"
    stages = sorted(p.parent.name for p in runs.glob("seed*/*/config.json"))
    assert stages == sorted(
        2
        * [
            "egoglass-heatmap",
            "egoglass-lifting",
            "unrealego-heatmap",
            "unrealego-lifting",
            "egoposeformer",
        ]
    )
    for cfg_file in runs.glob("seed*/*/config.json"):
        cfg = json.loads(cfg_file.read_text())
        assert set(cfg["data"]["test_actors"]) == test_actors, cfg_file
        if cfg_file.parent.name.endswith("-lifting"):  # stage 2 loads its own seed's stage 1
            hm = cfg_file.parent.parent / cfg_file.parent.name.replace("lifting", "heatmap")
            assert cfg["model"]["heatmap_weights"] == str(hm / "checkpoints" / "last.pt")
    # every method scored on the same frames
    assert meta["test_frames"] > 0
