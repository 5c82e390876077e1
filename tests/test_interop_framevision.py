"""egogeom_models.interop.framevision against the FRAME reference implementation's own outputs.

The fixtures (tests/fixtures/framevision/, see its README) were made by running the reference's
code: two small checkpoints written by its Lightning training script, and its paper-size
backbone and STF on seeded weights. framevision itself is not needed here.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from egogeom_models.interop import framevision as fv
from egogeom_models.models import STF, FrameBackbone
from tests.framevision_reference import (
    backbone_inputs,
    digest,
    seeded_state_dict,
    stf_inputs,
)

FIXTURES = Path(__file__).parent / "fixtures" / "framevision"
REL = 1e-4


def _load_fixture(name: str) -> dict:
    return torch.load(FIXTURES / name, map_location="cpu", weights_only=True)


def assert_close_rel(ours: torch.Tensor, ref: torch.Tensor, rel: float = REL) -> None:
    """Max-norm relative error: ``max |ours - ref| <= rel * max |ref|`` (and the same shape)."""
    assert ours.shape == ref.shape
    err = float((ours.double() - ref.double()).abs().max())
    scale = float(ref.double().abs().max())
    assert err <= rel * scale, f"max error {err:.3g} > {rel} x {scale:.3g}"


def _lightning_like(tmp_path: Path, name: str, network: dict, state: dict) -> Path:
    """The layout framevision's checkpoints have (the networks were compiled)."""
    path = tmp_path / f"{name}.ckpt"
    blob = {
        "state_dict": {f"network._orig_mod.{k}": v for k, v in state.items()},
        "hyper_parameters": {"hydra": {"model": {"network": network}}},
    }
    torch.save(blob, path)
    return path


# ---------------------------------------------------------------------------------- checkpoints
def test_small_backbone_checkpoint_matches_reference() -> None:
    io = _load_fixture("small_io.pt")["backbone"]
    model = fv.load_backbone(FIXTURES / "backbone_small.ckpt")
    assert isinstance(model, FrameBackbone) and not model.training
    with torch.no_grad():
        out = fv.backbone_forward(model, **io["inputs"])
    for key, ref in io["outputs"].items():
        assert_close_rel(out[key], ref)


def test_small_stf_checkpoint_matches_reference() -> None:
    io = _load_fixture("small_io.pt")["stf"]
    model = fv.load_stf(FIXTURES / "stf_small.ckpt")
    assert isinstance(model, STF) and not model.training
    with torch.no_grad():
        out = fv.stf_forward(model, **io["inputs"])
    for key, ref in io["outputs"].items():
        assert_close_rel(out[key], ref)


def test_reference_checkpoint_format_is_read_as_data_only() -> None:
    ckpt = fv.read_checkpoint(FIXTURES / "backbone_small.ckpt")
    assert ckpt.network["_target_"] == fv.BACKBONE_TARGET
    assert ckpt.network["encoder"]["name"] == "timm/resnet50.fb_swsl_ig1b_ft_in1k"
    assert all(not k.startswith(("network.", "_orig_mod.")) for k in ckpt.state_dict)
    assert "encoder.model.conv1.weight" in ckpt.state_dict
    # the whole Hydra config came along (paths included: the one allow-listed class)
    assert isinstance(ckpt.hydra["logs-path"], Path)


# ---------------------------------------------------------------------------------- paper sizes
@pytest.mark.parametrize("stage", ["backbone", "stf"])
def test_paper_size_models_match_reference(stage: str, tmp_path: Path) -> None:
    fix = _load_fixture("paper_outputs.pt")
    entry = fix[stage]
    state = seeded_state_dict(entry["shapes"], fix["seed"])
    args = entry["input_args"]
    if stage == "backbone":
        inputs = backbone_inputs(args["size"], args["batch"], args["steps"], fix["seed"])
    else:
        inputs = stf_inputs(args["batch"], args["steps"], args["joints"], fix["seed"])
        # the reference's buffer: egogeom checks it against its own sinusoid and drops it
        from egogeom_models.models.frame_model.stf import _sinusoid

        T, D = args["steps"], entry["network"]["embed_dim"]
        state["transformer.positional_encoding.pos_enc"] = _sinusoid(T, D, inverted=True)[None]
    assert digest(inputs) == entry["inputs_sha256"], "the seeded inputs changed"
    path = _lightning_like(tmp_path, stage, entry["network"], state)
    model = fv.load_backbone(path) if stage == "backbone" else fv.load_stf(path)
    assert sum(p.numel() for p in model.parameters()) == entry["parameters"]
    forward = fv.backbone_forward if stage == "backbone" else fv.stf_forward
    with torch.no_grad():
        out = forward(model, **inputs)  # type: ignore[operator]
    for key, ref in entry["outputs"].items():
        assert_close_rel(out[key], ref)


def test_paper_parameter_counts_are_the_references() -> None:
    fix = _load_fixture("paper_outputs.pt")
    bb = FrameBackbone(fv.backbone_config(fix["backbone"]["network"]))
    stf = STF(fv.stf_config(fix["stf"]["network"]))
    assert sum(p.numel() for p in bb.parameters()) == 18_257_562
    assert sum(p.numel() for p in stf.parameters()) == 25_288_749


# ---------------------------------------------------------------------------------- refusals
class _Payload:
    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (print, ("this must never run",))


def test_checkpoint_that_would_run_code_is_refused(tmp_path: Path, capsys) -> None:
    path = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": _Payload()}, path)
    with pytest.raises(ValueError, match="cannot be read as data only"):
        fv.read_checkpoint(path)
    assert "must never run" not in capsys.readouterr().out


@pytest.mark.parametrize(
    "blob, match",
    [
        ({"state_dict": {"network.x": torch.zeros(1)}}, "no hyper_parameters"),
        ({"hyper_parameters": {}}, "no 'state_dict'"),
        (
            {
                "state_dict": {"loss_fn.w": torch.zeros(1)},
                "hyper_parameters": {"hydra": {"model": {"network": {"_target_": "x"}}}},
            },
            "no 'network.\\*' weights",
        ),
    ],
)
def test_not_a_framevision_checkpoint(tmp_path: Path, blob: dict, match: str) -> None:
    path = tmp_path / "x.ckpt"
    torch.save(blob, path)
    with pytest.raises(ValueError, match=match):
        fv.read_checkpoint(path)


def test_missing_and_garbage_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no checkpoint file"):
        fv.read_checkpoint(tmp_path / "none.ckpt")
    (tmp_path / "g.ckpt").write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match=str(tmp_path / "g.ckpt")):
        fv.read_checkpoint(tmp_path / "g.ckpt")


def _backbone_network() -> dict:
    return dict(_load_fixture("paper_outputs.pt")["backbone"]["network"])


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda n: n["head_class"].update(normalization="batch"), "normalization"),
        (lambda n: n["head_class"].update(conv_hidden_factor=[4, 4]), "one hidden layer"),
        (lambda n: n["encoder"].update(out_indices=[2]), "out_indices"),
        (lambda n: n["encoder"].update(name="timm/vit_base_patch16_224"), "only"),
        (lambda n: n["encoder"].update(drop_rate=0.1), "does not model"),
        (lambda n: n.update(num_views=1), "num_views"),
        (lambda n: n.update(_target_="framevision.model.STF"), "not a backbone"),
    ],
)
def test_unsupported_backbone_configs_are_named(edit, match: str) -> None:
    net = _backbone_network()
    net["head_class"] = dict(net["head_class"])
    net["encoder"] = dict(net["encoder"])
    edit(net)
    with pytest.raises(ValueError, match=match):
        fv.backbone_config(net)


def test_stf_floor_settings_are_read() -> None:
    net = dict(_load_fixture("paper_outputs.pt")["stf"]["network"])
    cfg = fv.stf_config(net)
    assert (cfg.ff, cfg.window, cfg.dim, cfg.heads, cfg.layers) == (2048, 20, 512, 32, 8)
    assert cfg.floor_offset == -0.75 and cfg.readout == "linear"
    net["transform_kwargs"] = {"align_z_to": "x", "y_offset": -0.5}
    assert fv.stf_config(net).floor_offset == -0.5
    net["transform_kwargs"] = {"align_z_to": "z"}
    with pytest.raises(ValueError, match="align_z_to"):
        fv.stf_config(net)


def test_unexpected_weight_is_named(tmp_path: Path) -> None:
    ckpt = fv.read_checkpoint(FIXTURES / "stf_small.ckpt")
    state = {**ckpt.state_dict, "transformer.extra.weight": torch.zeros(2)}
    path = _lightning_like(tmp_path, "stf", ckpt.network, state)
    with pytest.raises(ValueError, match="transformer.extra.weight"):
        fv.load_stf(path)


def test_skewed_intrinsics_are_refused() -> None:
    io = _load_fixture("small_io.pt")["backbone"]["inputs"]
    K = io["K"].clone()
    K[..., 0, 1] = 0.01
    model = fv.load_backbone(FIXTURES / "backbone_small.ckpt")
    with pytest.raises(ValueError, match="skew"):
        fv.backbone_forward(model, io["images"], K, io["d"])


def test_paper_preset_is_the_reference_architecture() -> None:
    """The ``paper`` stereo preset builds the reference's networks: the same configs as an
    imported checkpoint's in every architectural field, and its parameter counts."""
    from egogeom_models.config.presets import stereo_preset

    fix = _load_fixture("paper_outputs.pt")
    bb, stf = stereo_preset("paper").model, stereo_preset("paper", "stf").model
    ref_bb, ref_stf = (
        fv.backbone_config(fix["backbone"]["network"]),
        fv.stf_config(fix["stf"]["network"]),
    )
    for f in (
        "num_joints",
        "head_hidden",
        "shared_head",
        "decoder",
        "depth_kind",
        "loss",
        "init_beta",
    ):
        assert getattr(bb, f) == getattr(ref_bb, f), f
    assert (bb.trunk.arch, bb.trunk.width, bb.trunk.blocks) == ("resnet50", 64, None)
    for f in ("views", "window", "dim", "ff", "heads", "layers", "dropout", "pos_encoding",
              "readout", "target", "loss", "up", "floor_height", "floor_offset"):  # fmt: skip
        assert getattr(stf, f) == getattr(ref_stf, f), f
    assert sum(p.numel() for p in FrameBackbone(bb).parameters()) == fix["backbone"]["parameters"]
    assert sum(p.numel() for p in STF(stf).parameters()) == fix["stf"]["parameters"]


@pytest.mark.parametrize("stage", ["backbone", "stf"])
def test_paper_preset_recipe_is_the_references(stage: str) -> None:
    """The recipe read from the Hydra config the reference stored in its own checkpoints
    (the experiment files it trains with), against the ``paper`` preset's stage."""
    from egogeom_models.config.presets import stereo_preset
    from egogeom_models.config.presets.stereo import STF_UNDERSAMPLE, STF_WINDOW

    hydra = fv.read_checkpoint(FIXTURES / f"{stage}_small.ckpt").hydra
    training, sched = hydra["training"], hydra["lr_scheduler"]["scheduler"]
    cfg = stereo_preset("paper", stage)
    o = cfg.optim
    assert (o.lr, o.weight_decay, o.epochs, o.batch_size) == (
        training["learning_rate"],
        training["weight_decay"],
        training["epochs"],
        training["batch_size"],
    )
    assert sched["_target_"].endswith("OneCycleLR") and o.schedule == "onecycle"
    assert (o.pct_start, sched["max_lr"]) == (sched["pct_start"], o.lr)
    assert hydra["optimizer"]["_target_"] == "torch.optim.AdamW"
    assert cfg.precision == training["trainer"]["precision"] == "16-mixed"
    assert o.grad_clip == training["trainer"]["gradient_clip_val"]
    if stage == "backbone":
        assert list(cfg.data.image_size) == training["image_size"]
        assert cfg.data.num_workers == training["num_workers"]
        assert cfg.model.trunk.weights == "timm:" + hydra["model"]["network"]["encoder"][
            "name"
        ].removeprefix("timm/")
    else:
        assert (cfg.data.window, cfg.data.undersample) == (STF_WINDOW, STF_UNDERSAMPLE)
        assert (STF_WINDOW, STF_UNDERSAMPLE) == (
            hydra["dataset"]["sequence_length"],
            hydra["dataset"]["undersampling_factor"],
        )


def test_released_network_configs_are_the_references() -> None:
    """The constants describe the networks the reference's configs build (the paper-size
    fixture was made from them with ``pretrained=false``)."""
    fix = _load_fixture("paper_outputs.pt")
    bb = {**fix["backbone"]["network"]}
    bb["encoder"] = {**bb["encoder"], "pretrained": True}
    assert fv.BACKBONE_NETWORK == bb
    assert fv.STF_NETWORK == fix["stf"]["network"]
    cfg = fv.frame_config()
    assert cfg.backbone == fv.backbone_config(bb) and cfg.stf == fv.stf_config(
        fix["stf"]["network"]
    )
