"""egogeom_models: base protocol helpers, registry, ResNet trunk, heatmap+depth head."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from torchvision.models import resnet18

from egogeom.cameras import KannalaBrandt
from egogeom.keypoints import pixels_to_cells
from egogeom_models.base import (
    PoseModel,
    check_batch,
    joints_loss,
    normalize_images,
)
from egogeom_models.models import EgoWholeBody, EgoWholeBodyConfig, Refiner, RefinerConfig
from egogeom_models.nn import (
    FisheyeViTConfig,
    HeatmapDepthHead,
    HeatmapsDepths,
    ResNetTrunk,
    TrunkConfig,
    load_pretrained,
)
from egogeom_models.registry import (
    build_model,
    config_from_dict,
    config_to_dict,
    dataclass_from_dict,
    model_config_type,
    model_names,
)


# ---------------------------------------------------------------------------------- trunk
def test_resnet50_trunk_stride16_1024_channels_at_256():
    trunk = ResNetTrunk(TrunkConfig("resnet50")).eval()
    with torch.no_grad():
        f = trunk(torch.zeros(1, 3, 256, 256))
    assert trunk.out_channels == 1024
    assert f.shape == (1, 1024, 16, 16)


@pytest.mark.parametrize("arch", ["resnet18", "resnet34"])
def test_basic_block_trunks(arch):
    trunk = ResNetTrunk(TrunkConfig(arch)).eval()
    with torch.no_grad():
        f = trunk(torch.zeros(2, 3, 64, 96))
    assert trunk.out_channels == 256 and f.shape == (2, 256, 4, 6)
    # layer4 is gone: the trunk has no 512-channel stage and no classifier
    assert not any(n.startswith(("layer4", "fc")) for n, _ in trunk.named_parameters())


@pytest.mark.parametrize(
    ("arch", "width", "blocks", "channels"),
    [
        ("resnet18", 16, (1, 1, 1), 64),
        ("resnet18", 32, None, 128),
        ("resnet50", 16, (1, 1, 1), 256),
    ],
)
def test_small_trunks(arch, width, blocks, channels):
    trunk = ResNetTrunk(TrunkConfig(arch, width=width, blocks=blocks))
    f = trunk(torch.randn(2, 3, 128, 128))
    assert trunk.out_channels == channels and f.shape == (2, channels, 8, 8)
    f.square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in trunk.parameters())


def test_trunk_loads_local_weights_and_ignores_last_stage(tmp_path):
    ref = resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save(ref.state_dict(), path)
    trunk = ResNetTrunk(TrunkConfig("resnet18", weights=str(path)))
    # building reads nothing: the trunk is still randomly initialised
    assert not torch.equal(trunk.stem[0].weight, ref.conv1.weight)
    assert load_pretrained(trunk) == [f"ResNetTrunk: {path} ({path})"]
    torch.testing.assert_close(trunk.stem[0].weight, ref.conv1.weight)
    torch.testing.assert_close(trunk.layer3[1].conv2.weight, ref.layer3[1].conv2.weight)
    torch.testing.assert_close(trunk.stem[1].running_var, ref.bn1.running_var)
    # also a {"state_dict": ...} checkpoint
    torch.save({"state_dict": ref.state_dict()}, tmp_path / "ckpt.pt")
    again = ResNetTrunk(TrunkConfig("resnet18", weights=str(tmp_path / "ckpt.pt")))
    load_pretrained(again)
    torch.testing.assert_close(
        again.layer2[0].downsample[0].weight, ref.layer2[0].downsample[0].weight
    )


def test_trunk_weight_errors(tmp_path):
    missing = ResNetTrunk(TrunkConfig("resnet18", weights=str(tmp_path / "nope.pth")))  # builds
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_pretrained(missing)
    torch.save(resnet18(weights=None).state_dict(), tmp_path / "r18.pth")
    with pytest.raises(ValueError, match="does not match the resnet50 trunk"):
        load_pretrained(ResNetTrunk(TrunkConfig("resnet50", weights=str(tmp_path / "r18.pth"))))
    with pytest.raises(ValueError, match="arch"):
        ResNetTrunk(TrunkConfig("resnet101"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="blocks"):
        ResNetTrunk(TrunkConfig("resnet18", blocks=(1, 0, 1)))
    with pytest.raises(ValueError, match="images"):
        ResNetTrunk(TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)))(torch.zeros(3, 64, 64))


# ---------------------------------------------------------------------------------- head
@pytest.mark.parametrize("views", [1, 2])
def test_head_shapes_and_initial_depth(views):
    head = HeatmapDepthHead(64, 15, hidden=32, views=views, depth_init=0.8)
    out = head(torch.randn(3, 64, 5, 7))
    assert isinstance(out, HeatmapsDepths)
    assert out.heatmaps.shape == out.depthmaps.shape == (3, views, 15, 5, 7)
    assert (out.depthmaps - 0.8).abs().max() < 0.05
    assert out.heatmaps.abs().max() < 0.05  # starts flat: soft-argmax at the centre
    with pytest.raises(ValueError, match="num_joints"):
        HeatmapDepthHead(64, 0)


@pytest.mark.parametrize("upsample", [1, 2])
def test_head_upsampling_gives_finer_maps_that_unproject(upsample):
    head = HeatmapDepthHead(64, 15, hidden=32, views=2, depth_init=0.8, upsample=upsample)
    out = head(torch.randn(2, 64, 6, 4))
    f = 2**upsample
    assert out.heatmaps.shape == out.depthmaps.shape == (2, 2, 15, 6 * f, 4 * f)
    assert (out.depthmaps - 0.8).abs().max() < 0.05 and out.heatmaps.abs().max() < 0.05
    with pytest.raises(ValueError, match="upsample"):
        HeatmapDepthHead(64, 15, upsample=-1)
    with pytest.raises(ValueError, match="upsample"):
        HeatmapDepthHead(64, 15, upsample=True)


class _FixedMaps(torch.nn.Module):
    """A head stand-in returning constructed maps (the trunk's output is ignored)."""

    def __init__(self, heat, depth):
        super().__init__()
        self.heat, self.depth = heat, depth

    def forward(self, features):
        return HeatmapsDepths(self.heat[:, None], self.depth[:, None])


def _kb(width, dtype=torch.float64, B=2):
    cams = []
    for i in range(B):
        K = torch.tensor(
            [
                [width / 3.0 + i, 0, (width - 1) / 2 + 0.7 * i],
                [0, width / 3.1, (width - 1) / 2 - 0.4],
                [0, 0, 1],
            ],
            dtype=dtype,
        )
        cams.append(
            KannalaBrandt.from_K_d(
                K, torch.tensor([0.03, -0.01, 0.002, 0.0], dtype=dtype), width, width
            )
        )
    left = KannalaBrandt.stack(cams, 0)
    return KannalaBrandt.stack([left, left], 1)  # (B, V=2)


def test_head_and_unprojection_recover_a_known_joint_through_kb():
    """Maps built around a known joint's projection give it back, through the model's own path
    (left view of the batch's cameras, 2.5D soft-argmax, range depth, KB unprojection)."""
    torch.manual_seed(0)
    B, J, S, h = 2, 3, 256, 16
    cams = _kb(S)
    # joints well inside the image and beyond 90 degrees off-axis is not needed here
    X = torch.tensor(
        [
            [[0.1, 0.2, 0.6], [-0.3, 0.15, 0.5], [0.05, -0.1, 0.9]],
            [[0.2, 0.3, 0.7], [-0.1, 0.4, 0.8], [0.0, 0.0, 1.0]],
        ],
        dtype=torch.float64,
    )
    uv, valid = cams[:, 0].project(X)
    assert valid.all()
    cells = pixels_to_cells(uv, (h, h), (S, S))  # (B, J, 2)
    assert (cells > 4).all() and (cells < h - 5).all()  # Gaussian far from the borders
    cols = torch.arange(h, dtype=torch.float64)
    gx = (cols - cells[..., 0, None]) ** 2  # (B, J, w)
    gy = (cols - cells[..., 1, None]) ** 2
    heat = -(gy[..., :, None] + gx[..., None, :]) / (2 * 1.0**2)  # sigma = 1 cell, beta = 1
    depth = X.norm(dim=-1)[..., None, None].expand(B, J, h, h).clone()
    cfg = EgoWholeBodyConfig(
        num_joints=J, trunk=TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)), head_hidden=8
    )
    model = EgoWholeBody(cfg).double()
    model.head = _FixedMaps(heat, depth)
    batch = {"images": torch.zeros(B, 1, 2, 3, S, S, dtype=torch.uint8), "cameras": cams}
    out = model(batch)
    torch.testing.assert_close(out["uv"], uv, atol=1e-5, rtol=0)
    torch.testing.assert_close(model.predict_camera(batch, out), X, atol=1e-6, rtol=0)
    assert out["valid"].all()
    # a wrong camera (the right view's intrinsics differ) would not give it back
    shifted = cams.replace(cx=cams.cx + 3.0)
    out2 = model({**batch, "cameras": shifted})
    assert (out2["joints_cam"] - X).norm(dim=-1).min() > 1e-3


# ---------------------------------------------------------------------------------- base
def test_base_helpers():
    x = torch.full((2, 1, 2, 3, 4, 4), 255, dtype=torch.uint8)
    n = normalize_images(x[:, 0, 0])
    torch.testing.assert_close(
        n[0, :, 0, 0],
        (1 - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor([0.229, 0.224, 0.225]),
    )
    with pytest.raises(KeyError, match="initial_cam"):
        check_batch({"cameras": 1}, {"cameras", "initial_cam"}, "Refiner")
    with pytest.raises(KeyError, match="initial_cam"):
        Refiner()(
            {
                "T_world_middle_tracked": torch.eye(4).expand(1, 1, 4, 4),
                "T_middle_cam": torch.eye(4).expand(1, 2, 4, 4),
            }
        )
    assert issubclass(Refiner, PoseModel) and issubclass(EgoWholeBody, PoseModel)
    with pytest.raises(TypeError):
        PoseModel()  # abstract


def test_joints_loss_kinds_and_zero_gradient():
    p = torch.zeros(2, 3, 3, requires_grad=True)
    t = torch.zeros(2, 3, 3)
    t[0, 0] = torch.tensor([0.3, 0.4, 0.0])
    loss, parts = joints_loss(p, t, "l2")
    assert math.isclose(parts["mpjpe_mm"], 500.0 / 6, rel_tol=1e-6)
    loss.backward()
    assert torch.isfinite(p.grad).all()  # zero-distance joints: zero, not NaN, gradient
    loss, _ = joints_loss(p, t, "mse")
    assert math.isclose(float(loss.detach()), 0.25 / 18, rel_tol=1e-6)
    with pytest.raises(ValueError, match="kind"):
        joints_loss(p, t, "l1")
    with pytest.raises(ValueError, match="differ"):
        joints_loss(p, t[:, :2])


# ---------------------------------------------------------------------------------- registry
def test_registry_builds_and_round_trips():
    assert {"egowholebody", "refiner"} <= set(model_names())
    assert model_config_type("refiner") is RefinerConfig
    r = build_model(RefinerConfig(frame="M", condition=True, hidden=(32,)))
    assert isinstance(r, Refiner) and r.config.frame == "M"
    cfg = EgoWholeBodyConfig(
        front_end="fisheye_vit",
        trunk=TrunkConfig("resnet18", width=16, blocks=(1, 2, 1)),
        vit=FisheyeViTConfig(grid=4, patch=4, dim=16, depth=1, heads=2),
    )
    d = config_to_dict(cfg)
    assert d["model"] == "egowholebody" and d["trunk"]["blocks"] == (1, 2, 1)
    import json

    back = config_from_dict(json.loads(json.dumps(d)))  # tuples become lists in JSON
    assert back == cfg and isinstance(back.trunk, TrunkConfig) and back.trunk.blocks == (1, 2, 1)
    assert isinstance(build_model(back), EgoWholeBody)
    with pytest.raises(ValueError, match="unknown keys"):
        dataclass_from_dict(RefinerConfig, {"frme": "L"})
    with pytest.raises(ValueError, match="unknown name"):
        config_from_dict({"model": "nope"})

    @dataclasses.dataclass
    class Other:
        x: int = 1

    with pytest.raises(TypeError, match="no model registered"):
        build_model(Other())
