"""The ``egogeom-models`` CLI: help, presets with overrides, train -> evaluate, cache -> refiner,
resume."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_training_support import toy_root

from egogeom_models.cli import main
from egogeom_models.config import experiment, from_dict, preset, to_dict, train_presets
from egogeom_models.training import read_jsonl


def test_help_lists_subcommands_and_presets(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert all(c in text for c in ("train", "cache", "evaluate"))
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    assert all(p in text for p in ("tiny", "cpu", "paper", "cpu-refiner"))
    with pytest.raises(SystemExit):
        main(["train", "paper", "--help"])
    assert "--optim.lr" in capsys.readouterr().out


def test_console_module_runs() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "egogeom_models.cli", "evaluate", "--help"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0 and "--checkpoint" in proc.stdout


def test_paper_preset_is_the_papers_settings() -> None:
    exp = experiment("paper")
    b, r = exp.backbone, exp.refiner
    assert (b.optim.lr, b.optim.weight_decay, b.optim.epochs, b.optim.batch_size) == (
        3e-5,
        1e-5,
        6,
        16,
    )
    assert b.data.image_size == (256, 256) and b.model.trunk.arch == "resnet50"
    assert (r.optim.lr, r.optim.weight_decay, r.optim.epochs, r.optim.batch_size) == (
        3e-4,
        1e-4,
        2,
        16,
    )
    for name, (_, cfg) in train_presets().items():
        assert from_dict(json.loads(json.dumps(to_dict(cfg)))) == cfg, name
    with pytest.raises(ValueError, match="preset"):
        preset("huge")


def test_train_evaluate_cache_refine_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = toy_root(tmp_path, n_actors=3, n_frames=8, images=True)
    common = ["--data.root", str(root), "--data.test-actors", "actor02", "--optim.epochs", "1"]
    main(["train", "tiny", *common, "--out", str(tmp_path / "b"), "--max-steps", "2"])
    out = capsys.readouterr().out
    assert "trained 2 steps" in out and "MPJPE" in out
    # resume with a larger budget continues from step 2
    main(["train", "tiny", *common, "--out", str(tmp_path / "b"), "--max-steps", "3", "--resume"])
    steps = [
        r["global_step"] for r in read_jsonl(tmp_path / "b" / "log.jsonl") if r["kind"] == "train"
    ]
    assert steps == [1, 2, 3]
    ckpt = tmp_path / "b" / "checkpoints" / "last.pt"
    main(["evaluate", "--checkpoint", str(ckpt), "--out", str(tmp_path / "e.json")])
    assert json.loads((tmp_path / "e.json").read_text())["num_frames"] == 2 * 8
    # cross-training caching (k = 2 over the two training actors), then a refiner in L on it
    cache = ["--data.cache-root", str(tmp_path / "cache"), "--data.cache-name", "ewb"]
    main(["cache", "tiny", *common, *cache, "--out", str(tmp_path / "ct"), "--folds", "2"])
    assert "fold1: trained on 1 sequences" in capsys.readouterr().out
    main(
        [
            "train",
            "tiny-refiner",
            *common,
            *cache,
            "--out",
            str(tmp_path / "r"),
            "--model.frame",
            "L",
        ]
    )
    assert "MPJPE" in capsys.readouterr().out
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert cfg["model"]["frame"] == "L" and cfg["data"]["cache_name"] == "ewb"


def test_cache_offers_only_first_stages() -> None:
    """`egogeom-models cache` lists the monocular model and the stereo backbone, never refiners
    or end-to-end baselines (their predictions do not feed a second stage)."""
    import contextlib
    import io

    from egogeom_models.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        main(["cache", "--help"])
    text = out.getvalue()
    assert "cpu-stereo" in text and "tiny" in text
    assert "egoglass" not in text and "egoposeformer" not in text and "refiner" not in text


def test_user_errors_print_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = toy_root(tmp_path, n_actors=2, n_frames=4)
    common = ["--data.root", str(root), "--data.test-actors", "actor01"]
    # a bad value is refused while parsing (tyro's error box, exit 2), before any work
    with pytest.raises(SystemExit) as e:
        main(["train", "tiny", *common, "--optim.batch-size", "0"])
    assert e.value.code == 2
    boxed = " ".join(capsys.readouterr().err.split())  # tyro wraps the box's lines
    assert "optim.batch_size: expected an integer >= 1, got 0" in boxed
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["train", "tiny", *common, "--out", str(afile)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("egogeom-models: error:") and str(afile) in err and "\n" not in err
    missing = tmp_path / "none.pt"
    assert main(["evaluate", "--checkpoint", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    with pytest.raises(ValueError, match="is a file"):
        main(["train", "tiny", *common, "--out", str(afile), "--debug"])
