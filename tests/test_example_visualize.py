"""examples/visualize.py on toy data (runs in CI): a one-step checkpoint through the CLI and an
untrained model built from a config through ``visualize_model``; the PNGs and the GIF exist, are
valid images of the expected size and frame count, and the prediction is drawn (an image with a
prediction differs from one without)."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest
from PIL import Image

from egogeom.io.toy import write_toy_dataset
from egogeom_models.config import DataConfig, OptimConfig, TrainConfig
from egogeom_models.models.egoposeformer import EgoPoseFormer, egoposeformer_config
from egogeom_models.training import train

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "visualize.py"


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("visualize")
    data = tmp / "data"
    write_toy_dataset(data, n_frames=6, image_size=(64, 64))
    cfg = TrainConfig(
        model=egoposeformer_config("tiny", frame="F"),
        data=DataConfig(
            root=data, test_actors=("actor01",), views=("left", "right"), image_size=(64, 64)
        ),
        optim=OptimConfig(lr=1e-3, epochs=1, batch_size=2),
        out=tmp / "runs" / "F",
        device="cpu",
        max_steps=1,
        progress=False,
        num_threads=1,
    )
    train(cfg)
    return tmp, cfg, runpy.run_path(str(EXAMPLE))


def _check_outputs(r: dict, n: int) -> None:
    assert len(r["pngs"]) == n
    sizes = set()
    for p in r["pngs"]:
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            assert im.format == "PNG"
            sizes.add(im.size)
    assert len(sizes) == 1 and min(next(iter(sizes))) > 200
    with Image.open(r["gif"]) as gif:
        assert gif.format == "GIF" and gif.n_frames == n and gif.is_animated == (n > 1)


def test_cli_on_a_checkpoint(toy) -> None:
    tmp, _, mod = toy
    out = tmp / "out_cli"
    done = mod["main"](
        [
            "--run",
            str(tmp / "runs" / "F"),
            "--data",
            str(tmp / "data"),
            "--out",
            str(out),
            "--frames",
            "3",
        ]
    )
    assert list(done) == ["runs_F"]
    r = done["runs_F"]
    # default: the first test sequence (actor01), its first action
    assert r["sequence"] == "actor01_seq1" and r["action"] == "jump"
    assert all(p.parent == out / "runs_F" for p in r["pngs"])
    _check_outputs(r, 3)


def test_several_models_on_the_same_frames_and_stacked(toy) -> None:
    tmp, _, mod = toy
    out = tmp / "out_two"
    ckpt = tmp / "runs" / "F" / "checkpoints" / "last.pt"
    argv = ["--run", str(tmp / "runs" / "F"), "--checkpoint", f"Named run={ckpt}"]
    done = mod["main"]([*argv, "--data", str(tmp / "data"), "--out", str(out), "--frames", "2"])
    assert list(done) == ["runs_F", "Named run"]
    assert done["runs_F"]["frames"] == done["Named run"]["frames"]
    with Image.open(done["runs_F"]["pngs"][0]) as im:
        w, h = im.size
    sheets = sorted((out / "all").glob("frame_*.png"))
    assert [p.name for p in sheets] == [p.name for p in done["runs_F"]["pngs"]]
    with Image.open(sheets[0]) as im:
        assert im.size == (w, 2 * h)
    with Image.open(next((out / "all").glob("*.gif"))) as gif:
        assert gif.n_frames == 2


def test_frames_every_model_predicts(toy) -> None:
    _, _, mod = toy
    assert mod["pick_frames"]([5, 1, 3, 9, 7], 3) == [1, 5, 9]
    assert mod["pick_frames"]([4], 3) == [4]
    with pytest.raises(ValueError, match="no frame every model"):
        mod["pick_frames"]([], 2)


def test_untrained_model_from_config_and_prediction_drawn(toy) -> None:
    tmp, cfg, mod = toy
    model = EgoPoseFormer(egoposeformer_config("tiny", frame="L"))
    r = mod["visualize_model"](
        model,
        cfg,
        tmp / "data",
        tmp / "out_api",
        sequence="actor00_seq1",
        action="walk",
        frames=2,
        label="untrained",
    )
    _check_outputs(r, 2)
    # the prediction layer is really drawn: the same frame without it differs
    import numpy as np
    import torch

    from egogeom.io.dataset import collate
    from egogeom_models.data import build_dataset

    ds = build_dataset(cfg.data, ["actor00_seq1"], images=True)
    batch = collate([ds[r["items"][0]]])
    names = [str(i) for i in range(15)]
    parents = [-1] + [0] * 14
    far = batch["joints_world"][:, -1].to(torch.float64).numpy() + 0.3
    a = mod["_fig_png"](mod["draw_frame"](batch, far, 0, names, parents, "x"))
    b = mod["_fig_png"](
        mod["draw_frame"](
            batch, batch["joints_world"][:, -1].double().numpy(), 0, names, parents, "x"
        )
    )
    assert a != b
    assert np.isfinite(far).all()


def test_model_on_cached_predictions(toy) -> None:
    """A second stage (here FRAME's fusion) reads a first stage's cache: drawn like the others."""
    import dataclasses

    import torch

    from egogeom_models.caching import cache_predictions
    from egogeom_models.models import FrameBackbone, Fusion
    from egogeom_models.models.frame_model.backbone import FrameBackboneConfig
    from egogeom_models.models.frame_model.fusion import FusionConfig
    from egogeom_models.nn import TrunkConfig

    tmp, cfg, mod = toy
    data = dataclasses.replace(cfg.data, cache_root=tmp / "cache", cache_name="bb")
    torch.manual_seed(0)
    backbone = FrameBackbone(
        FrameBackboneConfig(trunk=TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)))
    ).eval()
    meta = {"trained_on": ["actor00_seq1"], "run": "final"}
    cache_predictions(backbone, data, ["actor01_seq1"], "bb", meta, cache_root=tmp / "cache")
    fusion = Fusion(FusionConfig(views="stereo", frame="F", merge="mlp_avg")).eval()
    r = mod["visualize_model"](
        fusion,
        dataclasses.replace(cfg, data=data),
        tmp / "data",
        tmp / "out_cached",
        frames=2,
        label="fusion",
    )
    assert r["sequence"] == "actor01_seq1"
    _check_outputs(r, 2)


def test_bad_arguments(toy) -> None:
    tmp, cfg, mod = toy
    model = EgoPoseFormer(egoposeformer_config("tiny", frame="L"))
    with pytest.raises(ValueError, match="not the last frame of any window"):
        mod["visualize_model"](model, cfg, tmp / "data", tmp / "out_bad", at=[999])
    with pytest.raises(FileNotFoundError, match="no checkpoints"):
        mod["find_checkpoints"]([tmp / "data"], [])
    with pytest.raises(SystemExit):
        mod["main"](["--data", str(tmp / "data"), "--out", str(tmp / "x")])
