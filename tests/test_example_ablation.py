"""examples/ablation_table.py end to end on the ``tiny`` preset (runs in CI): every row of
Tab. "ablations" with finite numbers beside the paper's, the files, the same test frames for every
row, and the protocol read back from the run folders and caches (CT rows on predictions of models
that never saw the sequence, no-CT rows on the final backbone's declared in-sample predictions,
the test actors never trained on by any stage)."""

from __future__ import annotations

import json
import math
import runpy
from pathlib import Path

import numpy as np
import pytest
import torch

from egogeom.io import actor_of, list_actions, list_sequences
from egogeom_models.caching import cache_dir, read_cache
from egogeom_models.models.frame_model.fusion import ABLATION_ROWS
from egogeom_models.training import load_checkpoint

# Slow (make test-all, CI): the example generates data and trains every stage.
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "ablation_table.py"
COLUMNS = ("MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS")
MEAN_ROWS = ("mean pose (L)", "mean pose (F)")


@pytest.fixture(scope="module")
def ablation(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("stereo_ablation")
    mod = runpy.run_path(str(EXAMPLE))
    doc = mod["main"](["--preset", "tiny", "--out", str(tmp / "out"), "--data", str(tmp / "data")])
    return tmp, doc, mod


def test_every_row_has_finite_numbers_beside_the_paper(ablation) -> None:
    tmp, doc, mod = ablation
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    names = [mod["row_name"](r) for r in ABLATION_ROWS]
    assert len(set(names)) == len(ABLATION_ROWS) == 9
    assert [k for k in on_disk if k != "meta"] == [*names, *MEAN_ROWS]
    for row, name in zip(ABLATION_ROWS, names, strict=True):
        r = on_disk[name]
        fixed = row.fusion is not None and row.fusion["merge"] == "avg"
        n = 1 if fixed else 2  # tiny: 2 seeds; parameter-free rows are evaluated once
        assert r["seeds"] == ([0] if fixed else [0, 1])
        for key in COLUMNS:
            s = r["metrics"][key]
            assert len(s["values"]) == n, (name, key)
            assert all(math.isfinite(v) for v in s["values"]), (name, key)
            assert math.isfinite(s["mean"]) and s["std"] >= 0
        assert r["metrics"]["MPJPE"]["mean"] > 0
        assert r["paper_MPJPE"] == row.paper_mpjpe_mm
        assert r["cross_training"] == row.cross_training
        model = r["config"]["model"]
        if row.fusion is None:
            assert model["model"] == "stf"
        else:
            assert model["model"] == "fusion"
            assert all(model[k] == v for k, v in row.fusion.items()), name
        bb = r["backbone_config"]["model"]
        if row.backbone is None:
            assert bb["model"] == "egowholebody"
        else:
            assert bb["model"] == "frame_backbone"
            assert all(bb[k] == v for k, v in row.backbone.items()), name
        # every row on the STF's windows (same frames), undersample 2 = 15 Hz
        assert r["config"]["data"]["window"] == doc["meta"]["window"] == 8
        assert r["config"]["data"]["undersample"] == 2
    assert on_disk["Ours (STF) [F]"]["paper_MPJPE"] == 47.53
    assert on_disk["meta"]["timings_s"]["total"] > 0


def test_mean_pose_rows_on_the_stf_windows(ablation) -> None:
    """The no-image rows: one deterministic evaluation of all seven metrics, fitted on the
    training actors only, scored on the STF's windows (the same test frames as every row)."""
    tmp, doc, _ = ablation
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    stf = on_disk["Ours (STF) [F]"]
    for name, frame in zip(MEAN_ROWS, ("L", "F"), strict=True):
        r = on_disk[name]
        assert r["label"] == name and r["frame"] == frame and r["seeds"] == []
        for key in COLUMNS:
            s = r["metrics"][key]
            assert len(s["values"]) == 1 and math.isfinite(s["mean"]), (name, key)
        assert r["metrics"]["MPJPE"]["mean"] > 0
        assert r["fitted_on"] == sorted(doc["meta"]["train_sequences"])
        assert not set(r["fitted_on"]) & set(doc["meta"]["test_sequences"])
        assert r["config"]["model"]["model"] == "mean_pose"
        assert r["config"]["model"]["frame"] == frame
        for k in ("window", "undersample", "stride", "joints"):
            assert r["config"]["data"][k] == stf["config"]["data"][k], k
    # L and F differ (the tracked F moves with the head's pitch and height)
    assert on_disk[MEAN_ROWS[0]]["metrics"]["MPJPE"] != on_disk[MEAN_ROWS[1]]["metrics"]["MPJPE"]


def test_markdown_table(ablation) -> None:
    tmp, _, _ = ablation
    md = (tmp / "out" / "results.md").read_text()
    assert "| Method | Frame | CT | MPJPE (mm) | PA-MPJPE (mm)" in md
    for label in ("| w/o stereo | L | no |", "| w/ MLP | L+R | no |", "| Ours (STF) | F | yes |"):
        assert label in md
    assert md.count("| w/ MLP+avg+SH+LSA | ") == 2  # in M and in F
    for paper in ("| 87.94 |", "| 59.53 |", "| 54.08 |", "| 47.53 |"):
        assert paper in md
    lines = md.splitlines()
    head = next(ln for ln in lines if ln.startswith("| Method | Frame | CT |"))
    for name, frame in zip(MEAN_ROWS, ("L", "F"), strict=True):
        row = next(ln for ln in lines if ln.startswith(f"| {name} | {frame} | — |"))
        assert len(row.split("|")) == len(head.split("|")) and row.endswith("| — |")


def test_protocol_caches_and_runs(ablation) -> None:
    tmp, doc, _ = ablation
    data, out = tmp / "data", tmp / "out"
    test_actors = set(doc["meta"]["test_actors"])
    actors = sorted({actor_of(s) for s in list_sequences(data)})
    assert test_actors == set(actors[-2:])
    test_seqs = {s for s in list_sequences(data) if actor_of(s) in test_actors}
    train_seqs = set(list_sequences(data)) - test_seqs
    # no training run of any stage saw a test sequence; each recorded what it saw
    ckpts = sorted((out / "runs").glob("**/checkpoints/last.pt"))
    # backbones: egowholebody, stereo_indep, stereo_sh finals + stereo_sh_lsa 2 folds + final;
    # rows: 7 trained rows x 2 seeds
    assert len(ckpts) == 3 + 3 + 7 * 2
    for c in ckpts:
        seen = set(load_checkpoint(c)["extra"]["train_sequences"])
        assert seen and not seen & test_seqs, c
    # CT cache: each training sequence predicted by the fold that held it out
    for s in sorted(train_seqs | test_seqs):
        for a in list_actions(data, s):
            j, _, meta = read_cache(cache_dir(out / "cache", s, a, "stereo_sh_lsa"))
            assert j.shape[1:] == (2, 15, 3)
            assert s not in meta["trained_on"] and not set(meta["trained_on"]) & test_seqs
            assert (meta["run"] == "final") == (s in test_seqs)
            assert "in_sample" not in meta
            # no-CT caches: the final backbone everywhere; in-sample only where it trained
            for name, views in (
                ("stereo_sh_lsa-insample", 2),
                ("stereo_indep-insample", 2),
                ("egowholebody-insample", 1),
            ):
                j2, _, m2 = read_cache(cache_dir(out / "cache", s, a, name))
                assert j2.shape[1] == views and m2["run"] == "final"
                assert set(m2["trained_on"]) == train_seqs
                assert m2["in_sample"] is (s in train_seqs)
                if s in test_seqs and name == "stereo_sh_lsa-insample":
                    # the test actors get the same final model's predictions in both caches
                    np.testing.assert_allclose(j2, j, atol=1e-5)


def test_rerun_reuses_runs_and_caches(ablation) -> None:
    tmp, doc, mod = ablation
    again = mod["run"]("tiny", tmp / "out", data=tmp / "data")
    assert again["meta"]["data"]["generated_actions"] == 0
    for name, r in doc.items():
        if name != "meta":
            assert again[name]["metrics"]["MPJPE"]["values"] == r["metrics"]["MPJPE"]["values"]


def test_paired_backbones_spread_over_first_stage_seeds(ablation) -> None:
    """``--paired-backbones``: second-stage seed k reads first-stage seed k; seed 0 reuses the
    unpaired run's first stages and reproduces its numbers."""
    tmp, doc, mod = ablation
    out = tmp / "out"
    paired = mod["main"](
        ["--preset", "tiny", "--out", str(out), "--data", str(tmp / "data"), "--paired-backbones"]
    )
    meta = paired["meta"]
    assert meta["paired_backbones"] is True and meta["backbone_seeds"] == [0, 1]
    assert "first stages trained once per seed" in (out / "results.md").read_text()
    for row in ABLATION_ROWS:
        name = mod["row_name"](row)
        r, single = paired[name], doc[name]
        key = mod["backbone_key"](row)
        suffix = "" if row.cross_training else "-insample"
        assert r["caches"] == [key + suffix, f"{key}-seed1{suffix}"]
        values = r["metrics"]["MPJPE"]["values"]
        assert len(values) == 2 and all(math.isfinite(v) for v in values)
        # seed 0 on first-stage seed 0: the unpaired run's numbers (retrained in rows-paired)
        assert values[0] == pytest.approx(single["metrics"]["MPJPE"]["values"][0], rel=1e-5)
    for key in ("stereo_sh_lsa", "egowholebody"):
        b0 = load_checkpoint(out / "runs" / "backbones" / key / "final" / "checkpoints" / "last.pt")
        b1 = load_checkpoint(
            out / "runs" / "backbones" / f"{key}-seed1" / "final" / "checkpoints" / "last.pt"
        )
        assert json.loads(b1["config_json"])["seed"] == 1
        w0, w1 = (next(iter(b["model"].values())) for b in (b0, b1))
        assert not torch.equal(w0, w1)  # another draw of the first stage
