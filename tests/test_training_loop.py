"""The training loop: learning, exact resume, checkpoints, JSONL logs, samplers, evaluation."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from test_training_support import mlp_config, toy_root
from torch import Tensor

from egogeom.io import FrameDataset
from egogeom_models.base import PoseModel, target_left_cam
from egogeom_models.config import preset
from egogeom_models.data import ResumableSampler
from egogeom_models.training import JSONLLogger, read_jsonl, train
from egogeom_models.training.checkpoint import (
    CheckpointError,
    load_checkpoint,
    rng_state,
    set_rng_state,
)
from egogeom_models.training.evaluate import evaluate
from egogeom_models.training.loop import split_sequences


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toy"), n_actors=3, n_frames=24)


@pytest.fixture(scope="module")
def image_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toyimg"), n_actors=3, n_frames=8, images=True)


def test_loss_decreases(root: Path, tmp_path: Path) -> None:
    cfg = mlp_config(root, tmp_path / "run", epochs=5, batch_size=4)
    res = train(cfg)
    losses = [h["loss"] for h in res.history]
    assert len(losses) == 5 * (2 * 24 * 2 // 4)  # 2 train actors x 2 actions x 24 frames
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])
    log = read_jsonl(tmp_path / "run" / "log.jsonl")
    assert [r["global_step"] for r in log if r["kind"] == "train"] == list(
        range(1, len(losses) + 1)
    )
    assert sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir()) == [
        "epoch_001.pt",
        "epoch_002.pt",
        "epoch_003.pt",
        "epoch_004.pt",
        "epoch_005.pt",
        "last.pt",
    ]


def test_resume_reproduces_uninterrupted_run(root: Path, tmp_path: Path) -> None:
    # 24 steps per epoch: stop mid-epoch 1 (step 30), resume, compare steps 31..36 bitwise
    full = train(mlp_config(root, tmp_path / "full", max_steps=36))
    part = train(mlp_config(root, tmp_path / "part", max_steps=30))
    assert part.global_step == 30 and part.checkpoint is not None
    blob = load_checkpoint(part.checkpoint)
    assert blob["progress"] == {"epoch": 1, "batch": 6, "global_step": 30}
    rest = train(mlp_config(root, tmp_path / "part", max_steps=36, resume=True))
    assert [h["global_step"] for h in rest.history] == list(range(31, 37))
    assert [h["loss"] for h in rest.history] == [h["loss"] for h in full.history[30:]]
    for a, b in zip(
        full.module.state_dict().values(), rest.module.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b)
    # the log holds each step once, in order, after the resume marker
    steps = [
        r["global_step"]
        for r in read_jsonl(tmp_path / "part" / "log.jsonl")
        if r["kind"] == "train"
    ]
    assert steps == list(range(1, 37))


def test_resume_at_epoch_end_and_extending_epochs(root: Path, tmp_path: Path) -> None:
    full = train(mlp_config(root, tmp_path / "full", epochs=2))
    train(mlp_config(root, tmp_path / "part", epochs=1))
    rest = train(mlp_config(root, tmp_path / "part", epochs=2, resume=True))
    assert rest.history[0]["global_step"] == 25
    assert [h["loss"] for h in rest.history] == [h["loss"] for h in full.history[24:]]
    # nothing left to do: a resumed, finished run takes no step
    again = train(mlp_config(root, tmp_path / "part", epochs=2, resume=True))
    assert again.history == [] and again.global_step == 48


def test_resume_refuses_another_run(root: Path, tmp_path: Path) -> None:
    train(mlp_config(root, tmp_path / "r", max_steps=2))
    with pytest.raises(ValueError, match="another run"):
        train(mlp_config(root, tmp_path / "r", max_steps=4, resume=True, seed=1))
    with pytest.raises(ValueError, match="other sequences"):
        train(
            mlp_config(root, tmp_path / "r", max_steps=4, resume=True),
            train_sequences=["actor00_seq1"],
        )


def test_resume_ignores_where_files_live(root: Path, tmp_path: Path) -> None:
    """A run folder resumes under another cache folder or worker count (a copied run), but
    not when what it reads changes."""
    train(mlp_config(root, tmp_path / "r", max_steps=2))
    cfg = mlp_config(root, tmp_path / "r", max_steps=4, resume=True)
    moved = dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, cache_root=tmp_path / "elsewhere", num_workers=1)
    )
    assert train(moved).global_step == 4
    other = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, undersample=2))
    with pytest.raises(ValueError, match="differs in \\['data'\\]"):
        train(dataclasses.replace(other, max_steps=6))


@pytest.mark.parametrize(
    "augment", [{}, {"photometric": 1.0, "channel_shuffle": 1.0, "cutout": 0.5}]
)
def test_egowholebody_tiny_learns_and_resumes_exactly(
    image_root: Path, tmp_path: Path, augment: dict[str, float]
) -> None:
    base = preset("tiny")
    data = dataclasses.replace(base.data, root=image_root, test_actors=("actor02",), **augment)
    optim = dataclasses.replace(base.optim, epochs=3)
    cfg = dataclasses.replace(base, data=data, optim=optim, out=tmp_path / "full")
    full = train(cfg)  # 3 epochs of 8 steps (2 actors x 2 actions x 8 frames, batch 4)
    losses = [h["loss"] for h in full.history]
    assert len(losses) == 24 and np.mean(losses[-8:]) < np.mean(losses[:8])
    # max_steps does not change the schedule: steps 4-5 of a stopped-and-resumed run are the same
    train(dataclasses.replace(cfg, out=tmp_path / "part", max_steps=3))
    rest = train(dataclasses.replace(cfg, out=tmp_path / "part", max_steps=5, resume=True))
    np.testing.assert_allclose([h["loss"] for h in rest.history], losses[3:5], rtol=1e-6, atol=0)


def test_checkpoint_is_weights_only_with_config_versions_and_rng(
    root: Path, tmp_path: Path
) -> None:
    res = train(mlp_config(root, tmp_path / "r", max_steps=3))
    blob = torch.load(res.checkpoint, weights_only=True)
    cfg = json.loads(blob["config_json"])
    assert cfg["model"]["model"] == "test_mlp2d" and cfg["optim"]["lr"] == 3e-3
    assert {"torch", "numpy", "python", "egogeom"} <= set(blob["versions"])
    assert isinstance(blob["rng"]["torch"], torch.Tensor)
    assert set(blob["optimizer"]) == {"state", "param_groups"}
    assert (tmp_path / "r" / "config.json").is_file()


def test_rng_state_round_trip() -> None:
    import random

    s = rng_state()
    a = (torch.rand(3), np.random.rand(3), random.random())
    set_rng_state(s)
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_jsonl_logger_truncates_and_skips_torn_lines(tmp_path: Path) -> None:
    log = JSONLLogger(tmp_path / "log.jsonl")
    for s in range(1, 6):
        log.log("train", global_step=s, loss=float(s), bad=float("nan"))
    with open(tmp_path / "log.jsonl", "a") as f:
        f.write('{"kind": "train", "glob')  # a writer killed mid-line
    recs = read_jsonl(tmp_path / "log.jsonl")
    assert [r["global_step"] for r in recs] == [1, 2, 3, 4, 5] and recs[0]["bad"] is None
    log.truncate_after(3)
    assert [r["global_step"] for r in read_jsonl(tmp_path / "log.jsonl")] == [1, 2, 3]
    JSONLLogger(tmp_path / "other.jsonl", enabled=False).log("train", global_step=1)
    assert not (tmp_path / "other.jsonl").exists()


@given(
    n=st.integers(1, 40),
    world=st.integers(1, 4),
    seed=st.integers(0, 5),
    epoch=st.integers(0, 3),
    drop_last=st.booleans(),
    skip=st.integers(0, 12),
)
def test_sampler_shards_cover_and_skip_is_a_suffix(n, world, seed, epoch, drop_last, skip) -> None:
    shards = []
    for r in range(world):
        s = ResumableSampler(n, num_replicas=world, rank=r, seed=seed, drop_last=drop_last)
        s.set_epoch(epoch)
        full = list(s)
        assert len(full) == len(s) == s.per_rank()
        s.set_epoch(epoch, skip)
        assert list(s) == full[skip:] and len(s) == len(full[skip:])
        shards.append(full)
    flat = [i for sh in shards for i in sh]
    if drop_last:
        assert len(set(flat)) == len(flat) == (n // world) * world  # disjoint
    else:
        assert set(flat) == set(range(n))  # covering (padding repeats a few)
    again = ResumableSampler(n, num_replicas=world, rank=0, seed=seed, drop_last=drop_last)
    again.set_epoch(epoch)
    assert list(again) == shards[0]  # a function of (seed, epoch) only


class _Offset(PoseModel):
    """Predicts the ground truth in L plus a fixed offset (an oracle for the protocol test)."""

    inputs: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, offset: Tensor) -> None:
        super().__init__()
        self.offset = offset

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        return {"j": target_left_cam(batch) + self.offset}

    def loss(self, batch, out):  # pragma: no cover - not trained
        raise NotImplementedError

    def predict_camera(self, batch, out):
        return out["j"]


@pytest.mark.parametrize("offset_mm", [0.0, 37.0])
def test_evaluation_protocol_maps_L_to_world_with_gt_pose(root: Path, offset_mm: float) -> None:
    from egogeom_models.data import make_loader

    ds = FrameDataset(root, sequences=["actor00_seq1"], views=("left", "right"), window=2)
    loader = make_loader(ds, ResumableSampler(len(ds), shuffle=False), 8)
    d = torch.tensor([0.0, offset_mm / 1000, 0.0])
    res = evaluate(_Offset(d), loader)
    assert res.num_frames == 2 * 23  # every window's last frame, per action
    assert res["MPJPE"] == pytest.approx(offset_mm, abs=1e-3)  # rigid map keeps distances
    if offset_mm == 0:
        assert res["NPP"] == res.gt_reference["NPP"]  # the world floor of the ground truth


def test_split_is_disjoint_by_actor(root: Path) -> None:
    cfg = mlp_config(root, Path("unused"))
    data = dataclasses.replace(cfg.data, val_actors=("actor01",))
    tr, va, te = split_sequences(data)
    assert (tr, va, te) == (["actor00_seq1"], ["actor01_seq1"], ["actor02_seq1"])
    with pytest.raises(ValueError, match="also test"):
        split_sequences(dataclasses.replace(data, val_actors=("actor02",)))


def test_validation_metrics_are_logged_per_epoch(root: Path, tmp_path: Path) -> None:
    cfg = mlp_config(root, tmp_path / "r", epochs=2)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, val_actors=("actor01",)))
    res = train(cfg, eval_sequences=["actor02_seq1"])
    val = [r for r in read_jsonl(tmp_path / "r" / "log.jsonl") if r["kind"] == "val"]
    assert [r["epoch"] for r in val] == [1, 2] and all(r["MPJPE"] > 0 for r in val)
    assert res.eval is not None and (tmp_path / "r" / "eval.json").is_file()
    assert not ({"actor01_seq1", "actor02_seq1"} & res.module.seen)  # never trained on


KILLED_RUN = """
import sys
sys.path.insert(0, sys.argv[1])
from pathlib import Path
from test_training_support import mlp_config
from egogeom_models.training import train
train(mlp_config(Path(sys.argv[2]), Path(sys.argv[3]), epochs=200, checkpoint_every=5))
"""


def test_killed_run_resumes_exactly(root: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    script = tmp_path / "run.py"
    script.write_text(KILLED_RUN)
    tests_dir = str(Path(__file__).parent)
    proc = subprocess.Popen([sys.executable, str(script), tests_dir, str(root), str(out)])
    try:
        deadline = time.time() + 120
        while time.time() < deadline:  # wait for a few checkpoints, then kill without warning
            recs = read_jsonl(out / "log.jsonl")
            if recs and recs[-1].get("global_step", 0) >= 23:
                break
            assert proc.poll() is None, "the run ended before it was killed"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    at = load_checkpoint(out / "checkpoints" / "last.pt")["progress"]["global_step"]
    # the last checkpoint is a step checkpoint (every 5) or an epoch-end one, whichever came last
    assert at >= 20
    n = at + 8
    rest = train(mlp_config(root, out, epochs=200, checkpoint_every=5, resume=True, max_steps=n))
    full = train(mlp_config(root, tmp_path / "full", epochs=200, max_steps=n))
    assert [h["global_step"] for h in rest.history] == list(range(at + 1, n + 1))
    np.testing.assert_allclose(
        [h["loss"] for h in rest.history], [h["loss"] for h in full.history[at:]], rtol=1e-6, atol=0
    )
    steps = [r["global_step"] for r in read_jsonl(out / "log.jsonl") if r["kind"] == "train"]
    assert steps == list(range(1, n + 1))


def test_channels_last_changes_only_float_rounding(image_root: Path, tmp_path: Path) -> None:
    base = preset("tiny")
    data = dataclasses.replace(base.data, root=image_root, test_actors=("actor02",))
    cfg = dataclasses.replace(base, data=data, out=tmp_path / "plain", max_steps=3)
    plain = train(cfg)
    fast = train(dataclasses.replace(cfg, out=tmp_path / "cl", channels_last=True))
    conv = next(m for m in fast.module.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    np.testing.assert_allclose(
        [h["loss"] for h in fast.history], [h["loss"] for h in plain.history], rtol=1e-4
    )


def test_resume_refuses_changed_optimizer_unless_allowed(root: Path, tmp_path: Path) -> None:
    """The optimizer and schedule are part of the run's identity (a changed batch size would
    also change the epoch count); the evaluation batch is not."""
    train(mlp_config(root, tmp_path / "r", max_steps=2))
    cfg = mlp_config(root, tmp_path / "r", max_steps=4, resume=True)
    for change in ({"lr": cfg.optim.lr * 10}, {"batch_size": 2}):
        with pytest.raises(ValueError, match="allow-changed-optim") as e:
            train(dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, **change)))
        assert str(list(change)) in str(e.value)
    evb = dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, eval_batch_size=3))
    assert train(evb).global_step == 4
    lr = dataclasses.replace(
        cfg, max_steps=6, allow_changed_optim=True, optim=dataclasses.replace(cfg.optim, lr=0.5)
    )
    assert train(lr).global_step == 6


def test_corrupt_last_checkpoint_falls_back_to_newest_epoch(root: Path, tmp_path: Path) -> None:
    """A truncated last.pt names itself in a warning; the run resumes from the newest epoch
    file that loads and reproduces the uninterrupted run bit for bit."""
    full = train(mlp_config(root, tmp_path / "full", epochs=3))
    train(mlp_config(root, tmp_path / "part", epochs=2))  # epoch_001, epoch_002, last (= 2)
    ckpts = tmp_path / "part" / "checkpoints"
    last = ckpts / "last.pt"
    last.write_bytes(last.read_bytes()[:100])
    (ckpts / "epoch_002.pt").write_bytes(b"garbage")
    with pytest.warns(RuntimeWarning, match="last.pt cannot be read"):
        rest = train(mlp_config(root, tmp_path / "part", epochs=3, resume=True))
    assert rest.history[0]["global_step"] == 25  # from epoch_001
    assert [h["loss"] for h in rest.history] == [h["loss"] for h in full.history[24:]]
    with pytest.raises(CheckpointError, match="last.pt cannot be read"):
        load_checkpoint(_truncated(ckpts))
    for p in ckpts.iterdir():
        p.write_bytes(b"x")
    with pytest.raises(CheckpointError, match="no checkpoint loads"), pytest.warns(RuntimeWarning):
        train(mlp_config(root, tmp_path / "part", epochs=4, resume=True))


def _truncated(folder: Path) -> Path:
    path = folder / "last.pt"
    path.write_bytes(b"\x00" * 10)
    return path


def test_mirror_right_trains_on_both_views_and_only_in_training(
    image_root: Path, tmp_path: Path
) -> None:
    """With mirror_right the training set holds the left views and the right views mirrored
    (twice the steps per epoch); evaluation reads the left views as stored; resume is exact."""
    base = preset("tiny")
    data = dataclasses.replace(
        base.data, root=image_root, test_actors=("actor02",), mirror_right=True
    )
    cfg = dataclasses.replace(base, data=data, out=tmp_path / "m")
    full = train(cfg, eval_sequences=["actor02_seq1"])
    assert len(full.history) == 2 * 16  # 2 epochs of (32 left + 32 mirrored) / batch 4
    assert full.eval is not None and full.eval.num_frames == 2 * 8
    train(dataclasses.replace(cfg, out=tmp_path / "part", max_steps=20))
    rest = train(dataclasses.replace(cfg, out=tmp_path / "part", resume=True))
    np.testing.assert_allclose(
        [h["loss"] for h in rest.history], [h["loss"] for h in full.history[20:]], rtol=1e-6
    )
    stereo = dataclasses.replace(data, views=("left", "right"))
    with pytest.raises(ValueError, match="mirror_right"):
        train(dataclasses.replace(cfg, data=stereo, out=tmp_path / "s"))


def test_memoized_items_build_each_item_once() -> None:
    from egogeom_models.data import MemoizedItems

    calls: list[int] = []

    class Counting(torch.utils.data.Dataset):
        def __len__(self) -> int:
            return 3

        def __getitem__(self, i: int) -> dict:
            calls.append(i)
            return {"x": torch.full((2,), float(i))}

    ds = MemoizedItems(Counting())
    first = [ds[i] for i in range(3)]
    first[0]["extra"] = 1  # a consumer's change stays in its copy
    again = [ds[i] for i in (2, 0, 1)]
    assert calls == [0, 1, 2] and len(ds) == 3 and "extra" not in again[1]
    assert torch.equal(again[1]["x"], torch.zeros(2))


def test_memoized_items_stop_keeping_items_at_the_byte_budget() -> None:
    from egogeom_models.data import MemoizedItems

    calls: list[int] = []

    class Counting(torch.utils.data.Dataset):
        def __len__(self) -> int:
            return 4

        def __getitem__(self, i: int) -> dict:
            calls.append(i)
            return {"x": torch.zeros(10, dtype=torch.uint8), "name": f"item{i}"}

    ds = MemoizedItems(Counting(), max_bytes=25)  # room for two items of 10 bytes
    for _ in range(2):
        got = [ds[i] for i in range(4)]
    assert calls == [0, 1, 2, 3, 2, 3] and ds.nbytes == 20
    assert [g["name"] for g in got] == ["item0", "item1", "item2", "item3"]
    with pytest.raises(ValueError, match="max_bytes"):
        MemoizedItems(Counting(), max_bytes=-1)
