"""The stereo/temporal data path of FRAME: a stereo backbone's cache holds both views, the
cached dataset hands them to fusion/STF as ``initial_views``, the in-sample (no-CT) cache is
declared, not silently accepted, and the FRAME presets parse and train through the CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_training_support import toy_root

from egogeom.io import DatasetError, FrameDataset, collate, list_actions
from egogeom_models.caching import cache_dir, cache_predictions, read_cache, write_cache
from egogeom_models.config import (
    STF_UNDERSAMPLE,
    STF_WINDOW,
    DataConfig,
    ModelConfig,
    stereo_experiment,
    stereo_preset,
    train_presets,
)
from egogeom_models.data import CachedPredictions, model_needs
from egogeom_models.models import (
    FRAME,
    STF,
    EgoWholeBody,
    FrameBackbone,
    FrameBackboneConfig,
    FRAMEConfig,
    Fusion,
    FusionConfig,
    Refiner,
    STFConfig,
)
from egogeom_models.nn.trunk import TrunkConfig

J = 15
N_FRAMES = 10
TINY_BB = FrameBackboneConfig(
    trunk=TrunkConfig(arch="resnet18", width=8, blocks=(1, 1, 1)), head_hidden=8
)


@pytest.fixture(scope="module")
def stereo_cache(tmp_path_factory: pytest.TempPathFactory):
    """A tiny stereo backbone's predictions of a 2-actor toy set, cached under ``bb``."""
    tmp = tmp_path_factory.mktemp("stereo")
    root = toy_root(tmp, n_actors=2, n_frames=N_FRAMES, images=True)
    data = DataConfig(
        root=root, views=("left", "right"), image_size=(64, 48), cache_root=tmp / "cache"
    )
    torch.manual_seed(0)
    model = FrameBackbone(TINY_BB).eval()
    seqs = ["actor00_seq1", "actor01_seq1"]
    meta = {"trained_on": ["actor01_seq1"], "run": "fold0"}
    written = cache_predictions(
        model, data, seqs, "bb", meta, cache_root=tmp / "cache", batch_size=7
    )
    return tmp, root, data, model, written


def test_stereo_cache_holds_both_views_as_the_backbone_predicts_them(stereo_cache) -> None:
    tmp, root, data, model, written = stereo_cache
    assert len(written) == 4  # 2 sequences x 2 actions
    seq, act = "actor00_seq1", list_actions(root, "actor00_seq1")[0]
    joints, frames, meta = read_cache(cache_dir(tmp / "cache", seq, act, "bb"))
    assert joints.shape == (N_FRAMES, 2, J, 3) and joints.dtype == np.float32
    assert np.array_equal(frames, np.arange(N_FRAMES))
    assert meta["sequence"] == seq and meta["run"] == "fold0"
    # rows equal the model's per-view outputs on the same frames (independent forward here)
    ds = FrameDataset(
        root, sequences=[seq], views=("left", "right"), images=True, image_size=(64, 48)
    )
    idx = [i for i in range(len(ds)) if ds[i]["action"] == act]
    batch = collate([ds[i] for i in idx])
    with torch.no_grad():
        ref = model(batch)["joints_cam"].numpy()
    assert ref.shape == (N_FRAMES, 2, J, 3)
    np.testing.assert_allclose(joints, ref, rtol=1e-4, atol=1e-5)
    # the two views differ (the right view is not a copy of the left)
    assert np.abs(joints[:, 0] - joints[:, 1]).max() > 1e-4


def test_monocular_model_still_caches_one_view(stereo_cache) -> None:
    tmp, root, data, _, _ = stereo_cache
    from egogeom_models.models import EgoWholeBodyConfig

    mono = EgoWholeBody(
        EgoWholeBodyConfig(trunk=TrunkConfig(arch="resnet18", width=8, blocks=(1, 1, 1)))
    )
    d = dataclasses.replace(data, views=("left",))
    cache_predictions(mono, d, ["actor00_seq1"], "mono", {"trained_on": []}, cache_root=tmp / "c1")
    act = list_actions(root, "actor00_seq1")[0]
    joints, _, _ = read_cache(cache_dir(tmp / "c1", "actor00_seq1", act, "mono"))
    assert joints.shape == (N_FRAMES, 1, J, 3)
    frames = FrameDataset(root, sequences=["actor00_seq1"], views=("left",), window=2)
    item = CachedPredictions(frames, "mono", tmp / "c1")[0]
    assert item["initial_views"].shape == (2, 1, J, 3)
    assert torch.equal(item["initial_cam"], item["initial_views"][:, 0])


def test_cached_predictions_carry_every_view_over_the_window(stereo_cache) -> None:
    tmp, root, _, _, _ = stereo_cache
    frames = FrameDataset(
        root, sequences=["actor00_seq1"], views=("left", "right"), window=3, undersample=2
    )
    view = CachedPredictions(frames, "bb", tmp / "cache")
    item = view[2]
    assert item["initial_views"].shape == (3, 2, J, 3)
    assert torch.equal(item["initial_cam"], item["initial_views"][:, 0])
    joints, _, _ = read_cache(cache_dir(tmp / "cache", "actor00_seq1", item["action"], "bb"))
    want = torch.from_numpy(joints[item["frames"].numpy()])
    assert torch.equal(item["initial_views"], want.to(item["initial_views"].dtype))
    batch = collate([view[i] for i in range(4)])
    assert batch["initial_views"].shape == (4, 3, 2, J, 3)
    for i in (0, 2, len(view) - 1):  # where an item comes from: the frames' own answer
        seq, act, idx = view.locate(i)
        assert (seq, act) == (view[i]["sequence"], view[i]["action"])
        assert np.array_equal(idx, frames.locate(i)[2])


def test_model_needs_flags_the_cache_for_fusion_and_stf() -> None:
    for m in (Fusion(), STF(STFConfig(dim=32, ff=32, heads=4, layers=1)), Refiner()):
        assert model_needs(m) == {"images": False, "cached": True, "cameras": False}, m
    for m in (FrameBackbone(TINY_BB),):
        assert model_needs(m) == {"images": True, "cached": False, "cameras": True}


def test_model_needs_cameras_when_only_the_loss_projects_2d_targets() -> None:
    from egogeom_models.models import egoglass_config
    from egogeom_models.registry import build_model

    m = build_model(egoglass_config("tiny"))
    assert "cameras" not in m.inputs and "cameras" in m.targets
    assert model_needs(m) == {"images": True, "cached": False, "cameras": True}


def test_leak_guard_refuses_training_sequences_unless_the_cache_says_in_sample(
    stereo_cache,
) -> None:
    tmp, root, _, _, _ = stereo_cache
    frames = FrameDataset(root, sequences=["actor01_seq1"], views=("left", "right"))
    with pytest.raises(DatasetError, match="trained on actor01_seq1"):
        CachedPredictions(frames, "bb", tmp / "cache")[0]
    assert CachedPredictions(frames, "bb", tmp / "cache", check_leak=False)[0]["initial_views"].ndim
    # the same predictions written as a declared in-sample cache pass the guard
    for a in list_actions(root, "actor01_seq1"):
        j, f, meta = read_cache(cache_dir(tmp / "cache", "actor01_seq1", a, "bb"))
        write_cache(
            cache_dir(tmp / "ins", "actor01_seq1", a, "bb"), j, f, {**meta, "in_sample": True}
        )
        # a truthy non-boolean is not a declaration
        write_cache(cache_dir(tmp / "bad", "actor01_seq1", a, "bb"), j, f, {**meta, "in_sample": 1})
    assert CachedPredictions(frames, "bb", tmp / "ins")[0]["initial_views"].shape == (1, 2, J, 3)
    with pytest.raises(DatasetError, match="trained on"):
        CachedPredictions(frames, "bb", tmp / "bad")[0]


def test_fusion_and_stf_run_on_the_cached_batch(stereo_cache) -> None:
    tmp, root, _, _, _ = stereo_cache
    frames = FrameDataset(
        root, sequences=["actor00_seq1"], views=("left", "right"), window=4, undersample=2
    )
    batch = collate([CachedPredictions(frames, "bb", tmp / "cache")[i] for i in range(3)])
    fusion = Fusion(FusionConfig(hidden=(16,)))
    out = fusion(batch)
    assert fusion.predict_camera(batch, out).shape == (3, J, 3)
    stf = STF(STFConfig(window=4, dim=32, ff=32, heads=4, layers=1)).eval()
    out = stf(batch)
    assert out["joints_floor"].shape == (3, 4, J, 3)
    assert stf.predict_camera(batch, out).shape == (3, J, 3)
    loss, _ = stf.loss(batch, out)
    assert torch.isfinite(loss)


# ------------------------------------------------------------------------------ presets, CLI
def test_model_config_union_lists_the_frame_configs() -> None:
    members = set(ModelConfig.__args__)
    assert {FrameBackboneConfig, FusionConfig, STFConfig, FRAMEConfig} <= members


def test_paper_stereo_preset_is_the_papers_settings() -> None:
    exp = stereo_experiment("paper")
    b, f, s = exp.backbone, exp.fusion, exp.stf
    assert isinstance(b.model, FrameBackboneConfig) and b.model.trunk.arch == "resnet50"
    assert b.model.shared_head and b.model.lsa and b.data.image_size == (256, 256)
    assert (b.optim.lr, b.optim.weight_decay, b.optim.epochs, b.optim.batch_size) == (
        3e-5,
        1e-5,
        6,
        16,
    )
    assert isinstance(s.model, STFConfig)
    m = s.model
    # the FRAME reference implementation's STF (configs/model/stf.yaml, experiments/stf.yaml);
    # tests/test_interop_framevision.py holds the whole preset to the reference's own configs
    assert (m.layers, m.dim, m.ff, m.heads, m.window) == (8, 512, 2048, 32, 20)
    assert (m.pos_encoding, m.readout, m.target, m.loss) == (
        "sinusoidal_inverted",
        "linear",
        "world",
        "l2",
    )
    assert (s.optim.lr, s.optim.weight_decay, s.optim.epochs) == (3e-4, 1e-4, 4)
    assert isinstance(f.model, FusionConfig) and f.model.hidden == (512, 512)
    assert (f.optim.lr, f.optim.weight_decay, f.optim.epochs) == (3e-4, 1e-4, 2)
    for name in ("paper", "cpu", "tiny"):
        exp = stereo_experiment(name)
        assert exp.backbone.data.views == ("left", "right")
        assert exp.backbone.data.cache_name == exp.stf.data.cache_name == "frame_backbone"
        assert exp.stf.data.undersample == STF_UNDERSAMPLE == 2  # 15 Hz at 30 fps
        assert exp.stf.data.window == exp.stf.model.window
        assert exp.stf.data.image_size is None and exp.fusion.data.image_size is None
    assert stereo_experiment("cpu").stf.data.window == STF_WINDOW == 20
    with pytest.raises(ValueError, match="preset"):
        stereo_experiment("huge")
    with pytest.raises(ValueError, match="stage"):
        stereo_preset("tiny", "refiner")  # type: ignore[arg-type]


def test_stereo_backbone_matches_the_monocular_first_stage_but_for_the_views() -> None:
    from egogeom_models.config import experiment

    for name in ("tiny", "cpu", "paper"):
        mono, st = experiment(name).backbone, stereo_experiment(name).backbone
        assert st.model.trunk == mono.model.trunk
        assert st.optim == mono.optim and st.data.image_size == mono.data.image_size
        assert st.precision == mono.precision
        # paper: the reference's head width, a quarter of the head's input channels, in both
        hidden = 2 * mono.model.head_hidden if name == "paper" else mono.model.head_hidden
        assert st.model.head_hidden == hidden


def test_frame_presets_are_cli_presets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from egogeom_models.cli import main

    presets = train_presets()
    for name in ("tiny", "cpu", "paper"):
        for suffix in ("-stereo", "-fusion-refiner", "-stf-refiner"):
            assert name + suffix in presets
    # a stereo cache written above, then the tiny fusion and STF trained on it through the CLI
    root = toy_root(tmp_path, n_actors=3, n_frames=8)
    cache = tmp_path / "cache"
    for s in ("actor00_seq1", "actor01_seq1", "actor02_seq1"):
        for a in list_actions(root, s):
            rng = np.random.default_rng(len(s) + len(a))
            j = rng.normal(0, 0.3, (8, 2, J, 3)).astype(np.float32) + [0, 0, 1]
            write_cache(
                cache_dir(cache, s, a, "frame_backbone"), j, np.arange(8), {"trained_on": []}
            )
    common = ["--data.root", str(root), "--data.test-actors", "actor02", "--data.cache-root"]
    common += [str(cache), "--optim.epochs", "1", "--no-progress"]
    main(
        [
            "train",
            "tiny-fusion-refiner",
            *common,
            "--out",
            str(tmp_path / "f"),
            "--model.frame",
            "M",
        ]
    )
    assert "MPJPE" in capsys.readouterr().out
    cfg = json.loads((tmp_path / "f" / "config.json").read_text())
    assert cfg["model"]["model"] == "fusion" and cfg["model"]["frame"] == "M"
    main(
        [
            "train",
            "tiny-stf-refiner",
            *common,
            "--out",
            str(tmp_path / "s"),
            "--data.window",
            "3",
            "--model.window",
            "3",
        ]
    )
    assert "MPJPE" in capsys.readouterr().out
    cfg = json.loads((tmp_path / "s" / "config.json").read_text())
    assert cfg["model"]["model"] == "stf" and cfg["data"]["undersample"] == 2


def test_frame_model_reads_no_cache() -> None:
    assert (
        model_needs(FRAME(FRAMEConfig(backbone=TINY_BB, stf=STFConfig(dim=32, heads=4))))["cached"]
        is False
    )
