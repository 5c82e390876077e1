"""examples/monocular_frame_ablation.py end to end on the ``tiny`` preset (runs in CI): the five
rows + initial with finite numbers, the files, and the split/fold bookkeeping read back from the
run folders (checkpoints record their training sequences, caches their producing model's)."""

from __future__ import annotations

import json
import math
import runpy
from pathlib import Path

import pytest

from egogeom.io import actor_of, list_actions, list_sequences
from egogeom_models.caching import cache_dir, read_cache
from egogeom_models.training import load_checkpoint

# Slow (make test-all, CI): the demo's example generates data and trains its stages.
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "monocular_frame_ablation.py"
ROWS = ("initial", "L", "M", "F", "L+", "F+")
MEAN_ROWS = ("mean pose (L)", "mean pose (F)")
COLUMNS = ("MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS")


@pytest.fixture(scope="module")
def ablation(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("ablation")
    mod = runpy.run_path(str(EXAMPLE))
    doc = mod["main"](["--preset", "tiny", "--out", str(tmp / "out"), "--data", str(tmp / "data")])
    return tmp, doc, mod


def test_results_json_has_every_row_with_finite_numbers(ablation) -> None:
    tmp, doc, _ = ablation
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    for row in ROWS:
        r = on_disk[row]
        n = 1 if row == "initial" else 2  # tiny: 2 refiner seeds
        for key in ("MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS"):
            s = r["metrics"][key]
            assert len(s["values"]) == n, (row, key)
            assert all(math.isfinite(v) for v in s["values"]), (row, key)
            assert math.isfinite(s["mean"]) and s["std"] >= 0
            assert min(s["values"]) - 1e-9 <= s["mean"] <= max(s["values"]) + 1e-9
        assert r["metrics"]["MPJPE"]["mean"] > 0
    assert on_disk["F"]["config"]["model"]["frame"] == "F"
    assert on_disk["F+"]["config"]["model"]["condition"] is True
    assert on_disk["L"]["paper_MPJPE"] == 85.63 and on_disk["L+"]["paper_MPJPE"] is None
    assert on_disk["meta"]["timings_s"]["total"] > 0


def test_mean_pose_rows_on_the_same_frames_with_the_first_stage_ratio(ablation) -> None:
    tmp, doc, _ = ablation
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert [k for k in on_disk if k != "meta"] == [*ROWS, *MEAN_ROWS]
    train = sorted(on_disk["meta"]["train_sequences"])
    for name, frame in zip(MEAN_ROWS, ("L", "F"), strict=True):
        r = on_disk[name]
        assert r["label"] == name and r["frame"] == frame and r["seeds"] == []
        for key in COLUMNS:  # deterministic: one value per metric
            s = r["metrics"][key]
            assert len(s["values"]) == 1 and math.isfinite(s["mean"]), (name, key)
        assert r["metrics"]["MPJPE"]["mean"] > 0
        assert r["fitted_on"] == train  # the training actors only
        assert r["fit_frames"] == 3 * 2 * 30  # every stored frame of 3 actors x 2 actions
        assert r["config"]["model"] == {
            "model": "mean_pose",
            "frame": frame,
            "num_joints": 15,
            "up": "y",
            "floor_height": 0.0,
        }
        assert r["config"]["data"]["window"] == on_disk["L"]["config"]["data"]["window"]
    ratio = on_disk["mean pose (L)"]["first_stage_MPJPE_ratio"]
    want = (
        on_disk["initial"]["metrics"]["MPJPE"]["mean"]
        / (on_disk["mean pose (L)"]["metrics"]["MPJPE"]["mean"])
    )
    assert ratio == pytest.approx(want)
    md = (tmp / "out" / "results.md").read_text().splitlines()
    head = next(ln for ln in md if ln.startswith("| Refinement Frame |"))
    for name in MEAN_ROWS:  # a full row of the main table (and one in the body-part table)
        row = next(ln for ln in md if ln.startswith(f"| {name} |"))
        assert len(row.split("|")) == len(head.split("|")), row
        assert sum(ln.startswith(f"| {name} |") for ln in md) == 2
    assert f"first stage / mean pose (L): {ratio:.2f} (MPJPE)" in md


def test_markdown_table_and_plot(ablation) -> None:
    tmp, _, _ = ablation
    md = (tmp / "out" / "results.md").read_text()
    assert "| Refinement Frame | MPJPE (mm) | PA-MPJPE (mm) | 3D-PCK (%)" in md
    for row in ("| L |", "| M |", "| F |", "| L+ |", "| F+ |", "| none (first stage) |"):
        assert row in md
    assert "| 85.63 |" in md and "| 76.43 |" in md
    png = tmp / "out" / "per_joint_errors.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_held_out_actors_never_trained_on_or_cached_from_a_model_that_saw_them(ablation) -> None:
    tmp, doc, _ = ablation
    data, out = tmp / "data", tmp / "out"
    test_actors = set(doc["meta"]["test_actors"])
    actors = sorted({actor_of(s) for s in list_sequences(data)})
    assert test_actors == set(actors[-2:])  # fixed by name: the last two
    test_seqs = {s for s in list_sequences(data) if actor_of(s) in test_actors}
    # every training run (backbone folds, final, every refiner row/seed) recorded its sequences
    ckpts = sorted((out / "runs").glob("**/checkpoints/last.pt"))
    assert len(ckpts) == 3 + 5 * 2  # 2 folds + final, 5 rows x 2 seeds
    seen_by = {}
    for c in ckpts:
        seen = set(load_checkpoint(c)["extra"]["train_sequences"])
        assert seen and not seen & test_seqs, c
        seen_by[c.parent.parent.name] = seen
    train_seqs = set(list_sequences(data)) - test_seqs
    assert seen_by["final"] == train_seqs
    # each cached prediction comes from a model that never saw its sequence; test actors' from
    # the final model, training actors' from the fold that held them out
    for s in list_sequences(data):
        for a in list_actions(data, s):
            _, _, meta = read_cache(cache_dir(out / "cache", s, a, "egowholebody"))
            trained_on = set(meta["trained_on"])
            assert s not in trained_on and not trained_on & test_seqs
            assert trained_on == seen_by[meta["run"]]
            assert (meta["run"] == "final") == (s in test_seqs)


def test_rerun_reuses_data_cache_and_runs(ablation) -> None:
    tmp, doc, mod = ablation
    again = mod["run"]("tiny", tmp / "out", data=tmp / "data")
    assert again["meta"]["data"]["generated_actions"] == 0
    for row in (*ROWS, *MEAN_ROWS):  # finished runs resumed, mean poses refitted: same numbers
        assert again[row]["metrics"]["MPJPE"]["values"] == doc[row]["metrics"]["MPJPE"]["values"]
