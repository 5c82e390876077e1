"""benchmarks/gpu_check.py on a CPU (``--tiny``): every row it promises exists with sane values,
the report files are written, and its pieces (the steady-state rate, the data sources) are right.
The GPU numbers themselves come from a run on a GPU (docs/results.md)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
import torch

from egogeom.io import FrameDataset

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.py"


@pytest.fixture(scope="module")
def gc():
    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["gpu_check"] = module
    spec.loader.exec_module(module)
    return module


def check_report(report: dict, compiled: bool) -> None:
    assert report["device"] == "cpu" and report["tiny"] and report["timer"] == "wall clock"
    t = report["train"]
    assert t["steps"] == 8  # TINY.steps
    assert t["steps_per_s"] > 0 and t["steady_steps_per_s"] > 0
    assert t["steady_steps_per_s"] >= t["steps_per_s"]  # the whole call includes the setup
    assert t["peak_memory_gib"] is None and t["all_losses_finite"]
    streams = report["stream"]
    names = ["frame (tiny)", "framevision (tiny)"]
    modes = [False, True] if compiled else [False]
    assert [(r["name"], r["compile"]) for r in streams] == [(n, c) for n in names for c in modes]
    for r in streams:
        assert "error" not in r, r
        assert 0 < r["median_ms"] <= r["p90_ms"] and r["frames"] == 5 and r["paper_ms"] == 2.68
        # the streamed poses are the batched FRAME's on the same frames
        assert r["max_abs_diff_m"] is not None and r["max_abs_diff_m"] < 1e-5
    ops = ["project", "unproject", "project fwd+bwd", "memory copy"]
    assert [r["name"] for r in report["cameras"]] == [f"cpu f32 {op}" for op in ops]
    for r in report["cameras"]:
        assert r["ms"] > 0 and r["points"] == 2000
        assert (r["kornia_ms"] is None) == (r["name"].endswith("memory copy"))


def test_tiny_run_on_given_data_writes_every_row(gc, tmp_path: Path, capsys) -> None:
    data = tmp_path / "data"
    gc.main(["--tiny", "--write-data", str(data), "--source", "toy"])
    assert len(FrameDataset(data, images=True)) == 16  # 2 actors x 1 action x 8 frames
    out = tmp_path / "out"
    report = gc.main(["--tiny", "--data", str(data), "--no-compile", "--out", str(out)])
    check_report(report, compiled=False)
    assert report["train"]["data"] == f"{data} (given)"
    saved = json.loads((out / "gpu_check.json").read_text())
    assert saved == json.loads(json.dumps(report))
    md = (out / "gpu_check.md").read_text()
    assert md.startswith(f"# GPU check: {report['device_name']}")
    for needle in ("| tiny stereo backbone", "| frame (tiny) | off | 5 |", "cpu f32 unproject"):
        assert needle in md
    assert "| n/a |" in md  # no GPU memory on a CPU
    assert md in capsys.readouterr().out


@pytest.mark.slow
def test_tiny_run_generates_with_synth_and_compiles(gc, tmp_path: Path) -> None:
    report = gc.main(["--tiny", "--out", str(tmp_path)])
    check_report(report, compiled=True)
    assert report["train"]["data"].startswith("egogeom.synth, 16 stereo frames at 64 px")
    assert report["stream"][1]["compile_s"] > 0


def test_steady_rate_skips_the_first_epoch_and_the_epoch_ends(gc) -> None:
    def rec(step: int, epoch: int, t: float) -> dict:
        return {"kind": "train", "global_step": step, "epoch": epoch, "time": t}

    # 4 steps an epoch, logged every 2: epoch 0 is slow (decoding), each epoch end adds 10 s
    recs = [rec(2, 0, 0.0), rec(4, 0, 9.0), rec(6, 1, 20.0), rec(8, 1, 21.0)]
    recs += [rec(10, 2, 32.0), rec(12, 2, 34.0), {"kind": "resume", "time": 99.0}]
    # kept: (6 -> 8) 2 steps in 1 s, (10 -> 12) 2 steps in 2 s
    assert gc.steady_rate(recs) == pytest.approx(4 / 3)
    one_epoch = [rec(1, 0, 0.0), rec(2, 0, 5.0), rec(3, 0, 5.5), rec(4, 0, 6.5)]
    assert gc.steady_rate(one_epoch) == pytest.approx(2 / 1.5)  # after the first interval
    assert gc.steady_rate(one_epoch[:2]) is None


def test_the_training_run_is_the_paper_stereo_preset_without_weight_files(gc, tmp_path) -> None:
    cfg = gc.train_config(gc.FULL, tmp_path / "d", tmp_path / "o", "cuda", None)
    assert cfg.model.trunk.arch == "resnet50" and cfg.model.trunk.weights is None
    assert cfg.data.views == ("left", "right") and cfg.data.image_size == (256, 256)
    assert cfg.max_steps == 200 and cfg.optim.batch_size == 16 and cfg.device == "cuda"
    assert cfg.precision == "16-mixed"  # the paper preset's, the reference's
    cpu = gc.train_config(gc.FULL, tmp_path / "d", tmp_path / "o", "cpu", None)
    assert cpu.precision == "32"
    given = gc.train_config(gc.FULL, tmp_path / "d", tmp_path / "o", "cuda", "bf16-mixed")
    assert given.precision == "bf16-mixed"
    # 512 frames / batch 16 = 32 steps an epoch: the log interval divides it
    s = gc.FULL.synth
    assert (s["n_actors"] * s["actions"] * s["frames"][0] // 16) % gc.FULL.log_every == 0


def test_the_extra_streaming_row_is_the_imported_reference_architecture(gc) -> None:
    from egogeom_models.interop import framevision as fv

    (entry,) = gc.extra_streaming_models()
    assert entry.name == "framevision"
    built = entry.build("tiny", torch.device("cpu"))
    frame = built.module.backbone, built.module.stf  # a StreamingFRAME of the imported model
    assert (
        frame[0].config.decoder == "framevision" and frame[0].config.unprojection == "fixed_point"
    )
    assert frame[1].config.ff == fv.TORCH_FEEDFORWARD and frame[1].config.readout == "linear"
    # the paper config is exactly what importing the released checkpoints builds
    paper = fv.frame_config()
    assert paper.backbone == fv.backbone_config(fv.BACKBONE_NETWORK)


def test_bad_data_folder_is_refused(gc, tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--data"):
        gc.main(["--tiny", "--data", str(tmp_path / "missing"), "--no-compile"])
