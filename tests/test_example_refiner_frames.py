"""examples/refiner_frames.py end to end on the ``tiny`` preset (runs in CI): rows L, M, F with
finite values of all seven metrics over two seeds, the frame the only config difference, and the
held-out actors never trained on (read back from the checkpoints)."""

from __future__ import annotations

import json
import math
import runpy
from pathlib import Path

import pytest

from egogeom.io import actor_of, list_sequences
from egogeom_models.training import load_checkpoint

# Slow (make test-all, CI): the example generates data and trains its stages.
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "refiner_frames.py"
COLUMNS = ("MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS")
MEAN_ROWS = ("mean pose (L)", "mean pose (F)")


@pytest.fixture(scope="module")
def frames_run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("refiner_frames")
    mod = runpy.run_path(str(EXAMPLE))
    doc = mod["main"](["--preset", "tiny", "--out", str(tmp / "out"), "--data", str(tmp / "data")])
    return tmp, doc, mod


def test_rows_finite_and_only_the_frame_differs(frames_run) -> None:
    tmp, doc, _ = frames_run
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    assert [k for k in on_disk if k != "meta"] == ["L", "M", "F", *MEAN_ROWS]
    for f in ("L", "M", "F"):
        r = on_disk[f]
        assert r["seeds"] == [0, 1]
        for key in COLUMNS:
            s = r["metrics"][key]
            assert len(s["values"]) == 2 and all(math.isfinite(v) for v in s["values"]), (f, key)
            assert math.isfinite(s["mean"]) and s["std"] >= 0
        assert r["metrics"]["MPJPE"]["mean"] > 0
        assert r["config"]["model"]["model"] == "egoposeformer"
        assert r["config"]["model"]["frame"] == f
    strip = [
        {
            **on_disk[f]["config"],
            "model": {**on_disk[f]["config"]["model"], "frame": None},
            "out": None,
        }
        for f in ("L", "M", "F")
    ]
    assert strip[0] == strip[1] == strip[2]
    # the seeds really differ (a row repeated under one seed would have std 0)
    assert on_disk["F"]["metrics"]["MPJPE"]["std"] > 0
    md = (tmp / "out" / "results.md").read_text()
    assert "| Anchor frame | MPJPE (mm) | PA-MPJPE (mm)" in md
    for f in ("L", "M", "F"):
        assert f"\n| {f} | " in md


def test_mean_pose_rows(frames_run) -> None:
    tmp, doc, _ = frames_run
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    md = (tmp / "out" / "results.md").read_text().splitlines()
    head = next(ln for ln in md if ln.startswith("| Anchor frame | MPJPE"))
    for name, frame in zip(MEAN_ROWS, ("L", "F"), strict=True):
        r = on_disk[name]
        assert r["frame"] == frame and r["seeds"] == []
        assert r["fitted_on"] == sorted(doc["meta"]["train_sequences"])
        for key in COLUMNS:
            s = r["metrics"][key]
            assert len(s["values"]) == 1 and math.isfinite(s["mean"]), (name, key)
        assert r["per_part"]["upper"]["mean"] > 0
        line = next(ln for ln in md if ln.startswith(f"| {name} |"))
        assert len(line.split("|")) == len(head.split("|"))


def test_held_out_actors_never_trained_on(frames_run) -> None:
    tmp, doc, _ = frames_run
    data = tmp / "data"
    actors = sorted({actor_of(s) for s in list_sequences(data)})
    assert set(doc["meta"]["test_actors"]) == set(actors[-2:])
    test_seqs = {s for s in list_sequences(data) if actor_of(s) in set(actors[-2:])}
    assert set(doc["meta"]["test_sequences"]) == test_seqs
    ckpts = sorted((tmp / "out" / "runs").glob("*/seed*/checkpoints/last.pt"))
    assert len(ckpts) == 3 * 2
    for c in ckpts:
        seen = set(load_checkpoint(c)["extra"]["train_sequences"])
        assert seen and not seen & test_seqs, c
        assert seen == set(list_sequences(data)) - test_seqs
    # every row scored on the same test frames
    for f in ("L", "M", "F"):
        ev = json.loads((tmp / "out" / "runs" / f / "seed0" / "eval.json").read_text())
        assert ev["num_frames"] == doc["meta"]["test_frames"] > 0
