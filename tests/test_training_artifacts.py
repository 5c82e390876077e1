"""What a run leaves beside its log: ``checkpoints/best.pt`` (the best validation metric, kept
across a resume) and the TensorBoard mirror of ``log.jsonl``."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_training_support import mlp_config, toy_root

from egogeom_models.training import read_jsonl, train
from egogeom_models.training.checkpoint import load_checkpoint
from egogeom_models.training.loop import _is_better


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toy"), n_actors=3, n_frames=24)


def _validated(root: Path, out: Path, **kw):  # type: ignore[no-untyped-def]
    cfg = mlp_config(root, out, **kw)  # 1 training actor: 12 steps per epoch
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, val_actors=("actor01",)))


def _val(out: Path) -> list[dict]:
    return [r for r in read_jsonl(out / "log.jsonl") if r["kind"] == "val"]


def test_best_checkpoint_is_the_epoch_of_the_lowest_validation_mpjpe(
    root: Path, tmp_path: Path
) -> None:
    out = tmp_path / "r"
    train(_validated(root, out, epochs=6))
    val = _val(out)
    mpjpe = [r["MPJPE"] for r in val]
    assert len(mpjpe) == 6 and len(set(mpjpe)) == 6
    epoch = val[int(np.argmin(mpjpe))]["epoch"]
    best = load_checkpoint(out / "checkpoints" / "best.pt")
    assert best["extra"]["best"] == {"metric": "MPJPE", "value": min(mpjpe), "epoch": epoch}
    twin = load_checkpoint(out / "checkpoints" / f"epoch_{epoch:03d}.pt")["model"]
    assert all(torch.equal(best["model"][k], twin[k]) for k in twin)
    assert best["progress"]["epoch"] == epoch
    # each new best is logged, at decreasing values
    bests = [r["value"] for r in read_jsonl(out / "log.jsonl") if r["kind"] == "best"]
    assert bests == sorted(bests, reverse=True) and bests[-1] == min(mpjpe)


def test_a_resumed_run_keeps_the_best_so_far(root: Path, tmp_path: Path) -> None:
    full = tmp_path / "full"
    train(_validated(root, full, epochs=4))
    part = tmp_path / "part"
    train(_validated(root, part, epochs=2))
    train(_validated(root, part, epochs=4, resume=True))
    a = load_checkpoint(full / "checkpoints" / "best.pt")["extra"]["best"]
    b = load_checkpoint(part / "checkpoints" / "best.pt")["extra"]["best"]
    assert a == b  # as if uninterrupted
    # a better best.pt than anything the resumed epochs reach is left alone
    path = part / "checkpoints" / "best.pt"
    blob = torch.load(path, weights_only=True)
    blob["extra"]["best"]["value"] = 0.5  # mm
    torch.save(blob, path)
    train(_validated(root, part, epochs=6, resume=True))
    assert len(_val(part)) == 6 and min(r["MPJPE"] for r in _val(part)) > 0.5
    assert load_checkpoint(path)["extra"]["best"]["value"] == 0.5
    # a fresh run in the folder starts a fresh best
    train(_validated(root, part, epochs=1))
    assert load_checkpoint(path)["extra"]["best"]["epoch"] == 1


def test_better_is_lower_except_for_percentages() -> None:
    assert _is_better("MPJPE", 10.0, 11.0) and not _is_better("MPJPE", 12.0, 11.0)
    assert _is_better("3D-PCK", 80.0, 70.0) and not _is_better("NPP", 60.0, 70.0)
    assert _is_better("MPJPE", 10.0, None) and not _is_better("MPJPE", float("nan"), None)


def _scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def _jsonl_scalars(out: Path) -> dict[str, list[tuple[int, float]]]:
    """What the mirror should hold: every number of every record, as float32, by kind/field."""
    want: dict[str, list[tuple[int, float]]] = {}
    for r in read_jsonl(out / "log.jsonl"):
        for k, v in r.items():
            if k not in ("kind", "time", "global_step") and isinstance(v, (int, float)):
                want.setdefault(f"{r['kind']}/{k}", []).append(
                    (r["global_step"], float(np.float32(v)))
                )
    return want


def test_tensorboard_mirrors_every_record_of_the_log(root: Path, tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    out = tmp_path / "r"
    cfg = _validated(root, out, epochs=3, tensorboard=True)
    train(dataclasses.replace(cfg, max_steps=30), eval_sequences=["actor02_seq1"])
    # resume from epoch 1's checkpoint: steps 13..30 are replayed, and must appear once
    (out / "checkpoints" / "last.pt").unlink()
    (out / "checkpoints" / "epoch_002.pt").unlink()
    train(dataclasses.replace(cfg, resume=True), eval_sequences=["actor02_seq1"])
    want = _jsonl_scalars(out)
    got = _scalars(out / "tensorboard")
    assert {"train/loss", "train/lr", "train/grad_norm", "val/MPJPE", "eval/MPJPE"} <= set(got)
    assert got == want
    assert [s for s, _ in got["train/loss"]] == list(range(1, 37))
    # a fresh run in the folder starts a fresh mirror
    train(dataclasses.replace(cfg, max_steps=2))
    assert _scalars(out / "tensorboard") == _jsonl_scalars(out)


def test_tensorboard_without_the_package_is_a_clear_error(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import fails as when not installed
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    cfg = mlp_config(root, tmp_path / "r", max_steps=1, tensorboard=True)
    with pytest.raises(ImportError, match=r"pip install 'egogeom\[tensorboard\]'"):
        train(cfg)
    assert not (tmp_path / "r" / "checkpoints").exists()  # refused before any work
