"""``egogeom-models import framevision``: the reference's checkpoints as a run folder that the
evaluator, the viewer's sources and the streaming model read like any other run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from egogeom import se3
from egogeom.io.toy import write_toy_dataset
from egogeom_models.base import normalize_images
from egogeom_models.cli import main
from egogeom_models.data import ResumableSampler, build_dataset, make_loader, model_needs
from egogeom_models.interop import framevision as fv
from egogeom_models.models import FRAME
from egogeom_models.training.evaluate import load_model

FIXTURES = Path(__file__).parent / "fixtures" / "framevision"
SIZE = 128  # the small fixture backbone's images


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("import")
    root = tmp / "data"
    seqs = ("actor00_seq1", "actor01_seq1")
    write_toy_dataset(root, sequences=seqs, actions=("walk",), n_frames=40, image_size=(SIZE, SIZE))
    run = tmp / "run"
    argv = ["import", "framevision", "--backbone", str(FIXTURES / "backbone_small.ckpt")]
    argv += ["--stf", str(FIXTURES / "stf_small.ckpt"), "--out", str(run)]
    argv += ["--data.root", str(root), "--data.test-actors", "actor01"]
    argv += ["--data.image-size", str(SIZE), str(SIZE)]
    assert main(argv) == 0
    return {"root": root, "run": run, "argv": argv}  # type: ignore[dict-item]


def test_run_folder_layout_and_record(imported: dict) -> None:
    run = imported["run"]
    for p in ("config.json", "checkpoints/last.pt", "backbone/config.json", "import.json"):
        assert (run / p).is_file(), p
    rec = json.loads((run / "import.json").read_text())
    assert rec["unprojection"] == "fixed_point" and len(rec["stf_sha256"]) == 64
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["data"]["views"] == ["left", "right"]
    assert (cfg["data"]["window"], cfg["data"]["undersample"]) == (20, 2)
    assert cfg["model"]["backbone"]["decoder"] == "framevision"


def test_imported_frame_equals_the_reference_path_on_dataset_windows(imported: dict) -> None:
    """The run's FRAME on a data-loader batch == the drop-in backbone_forward + stf_forward
    (held to the reference's outputs elsewhere) on the same frames, mapped to L."""
    model, cfg = load_model(imported["run"] / "checkpoints" / "last.pt")
    assert isinstance(model, FRAME)
    ds = build_dataset(cfg.data, ["actor01_seq1"], **model_needs(model))
    batch = next(iter(make_loader(ds, ResumableSampler(len(ds), shuffle=False), 2)))
    with torch.no_grad():
        ours = model.predict_camera(batch, model(batch))
        cams = batch["cameras"]
        K = cams.K / torch.tensor([SIZE, SIZE, 1.0], dtype=cams.K.dtype)[:, None]
        bb = fv.backbone_forward(model.backbone, normalize_images(batch["images"]), K, cams.d)
        T_mc = batch["T_middle_cam"]
        world = fv.stf_forward(
            model.stf, bb["joints_3D_cc"], T_mc[:, 0], T_mc[:, 1], batch["T_world_middle_tracked"]
        )["joints_3D"][:, 0]
    T_world_left = batch["T_world_middle_tracked"][:, -1] @ T_mc[:, 0]
    ref = se3.transform_points(se3.inverse(T_world_left), world)
    torch.testing.assert_close(ours, ref, rtol=1e-4, atol=1e-5)


def test_streaming_the_window_equals_the_batched_model(imported: dict) -> None:
    model, cfg = load_model(imported["run"] / "checkpoints" / "last.pt")
    ds = build_dataset(cfg.data, ["actor01_seq1"], **model_needs(model))
    item = next(iter(make_loader(ds, ResumableSampler(len(ds), shuffle=False), 1)))
    stream = model.streaming(item["cameras"][0], item["T_middle_cam"][0])
    with torch.no_grad():
        batched = model.predict_camera(item, model(item))
        for t in range(item["images"].shape[1]):
            last = stream(item["images"][:, t], item["T_world_middle_tracked"][:, t])
    torch.testing.assert_close(last, batched, rtol=1e-4, atol=1e-5)


def test_evaluate_scores_the_imported_run(imported: dict, tmp_path: Path, capsys) -> None:
    out = tmp_path / "eval.json"
    ckpt = imported["run"] / "checkpoints" / "last.pt"
    assert main(["evaluate", "--checkpoint", str(ckpt), "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    # one test action of 40 frames; windows of 20 steps at 15 Hz end at frames 38 and 39
    assert res["num_frames"] == 2
    assert "MPJPE" in capsys.readouterr().out
    bb = imported["run"] / "backbone" / "checkpoints" / "last.pt"
    assert main(["evaluate", "--checkpoint", str(bb), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["num_frames"] == 40


def test_existing_run_is_not_overwritten(imported: dict, capsys) -> None:
    before = (imported["run"] / "checkpoints" / "last.pt").stat().st_mtime_ns
    assert main(imported["argv"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (imported["run"] / "checkpoints" / "last.pt").stat().st_mtime_ns == before


def test_viewer_reads_the_imported_run(imported: dict) -> None:
    from egogeom_models.viewer_sources import load_sources

    sources = load_sources(imported["run"], imported["root"], "actor01_seq1", "walk")
    assert sources is not None and [s.name for s in sources] == ["run"]
    rows = torch.from_numpy(sources[0].joints_world).isfinite().all(-1).all(-1)
    assert rows.nonzero().flatten().tolist() == [38, 39]  # the two full 15 Hz windows
