"""FRAME stereo backbone: shapes (SH or per-view heads, LSA on/off), per-view cameras, training."""

from __future__ import annotations

import math

import pytest
import torch

from egogeom.io import FrameDataset, collate
from egogeom.io.toy import write_toy_dataset
from egogeom.keypoints import unproject_25d
from egogeom_models.base import normalize_images
from egogeom_models.models import FrameBackbone, FrameBackboneConfig
from egogeom_models.nn import TrunkConfig
from egogeom_models.registry import build_model, config_from_dict, config_to_dict

TINY = dict(trunk=TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)), head_hidden=16)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, n_frames=4, image_size=(64, 48))
    ds = FrameDataset(root, images=True, image_size=(32, 32))
    return collate([ds[i] for i in (0, 3, 5, 10)])


@pytest.mark.parametrize("shared_head", [True, False])
@pytest.mark.parametrize("lsa", [True, False])
def test_shapes_and_unprojection(batch, shared_head, lsa):
    torch.manual_seed(0)
    m = build_model(FrameBackboneConfig(shared_head=shared_head, lsa=lsa, **TINY)).eval()
    assert isinstance(m, FrameBackbone)
    assert hasattr(m, "head") == shared_head and hasattr(m, "heads") == (not shared_head)
    assert m.soft_argmax.log_beta.requires_grad == lsa
    with torch.no_grad():
        out = m(batch)
    B = batch["images"].shape[0]
    assert out["joints_cam"].shape == (B, 2, 15, 3) and out["uv"].shape == (B, 2, 15, 2)
    assert out["heatmaps"].shape == out["depthmaps"].shape == (B, 2, 15, 2, 2)
    assert out["depth"].shape == out["valid"].shape == (B, 2, 15)
    assert torch.isfinite(out["joints_cam"]).all()
    torch.testing.assert_close(m.predict_camera(batch, out), out["joints_cam"][:, 0])
    assert m.predict_views(batch, out) is out["joints_cam"]
    # each view goes through its own camera (an independent per-view unprojection)
    for v in range(2):
        ref = unproject_25d(
            batch["cameras"][:, v], out["heatmaps"][:, v], out["depthmaps"][:, v], 1.0
        )
        torch.testing.assert_close(out["joints_cam"][:, v], ref.points)


def test_shared_head_sees_both_views_independent_does_not(batch):
    torch.manual_seed(0)
    imgs = batch["images"].clone()
    imgs[:, :, 1] = 255 - imgs[:, :, 1]  # change the right image only
    other = {**batch, "images": imgs}
    for shared in (True, False):
        m = FrameBackbone(FrameBackboneConfig(shared_head=shared, **TINY)).eval()
        last = m.head.net[-1] if shared else m.heads[0].net[-1]
        torch.nn.init.normal_(last.weight, std=0.1)  # non-trivial maps
        with torch.no_grad():
            a, b = m(batch)["joints_cam"], m(other)["joints_cam"]
        left_moved = (a[:, 0] - b[:, 0]).abs().max()
        assert (a[:, 1] - b[:, 1]).abs().max() > 1e-4
        if shared:
            assert left_moved > 1e-4  # the left prediction reads the right features
        else:
            assert left_moved == 0  # independent heads: the left view sees only itself


def test_right_camera_changes_only_right_view(batch):
    m = FrameBackbone(FrameBackboneConfig(**TINY)).eval()
    cams = batch["cameras"]
    moved = cams.replace(cx=cams.cx + torch.tensor([0.0, 3.0]))
    with torch.no_grad():
        a, b = m(batch)["joints_cam"], m({**batch, "cameras": moved})["joints_cam"]
    torch.testing.assert_close(a[:, 0], b[:, 0])
    assert (a[:, 1] - b[:, 1]).abs().max() > 1e-4


@pytest.mark.parametrize("shared_head", [True, False])
def test_loss_decreases(batch, shared_head):
    torch.manual_seed(0)
    m = FrameBackbone(FrameBackboneConfig(shared_head=shared_head, **TINY))
    opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], 3e-3)
    losses = []
    for _ in range(15):
        loss, parts = m.loss(batch, m(batch))
        opt.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)
        opt.step()
        losses.append(parts["loss"])
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.5 * losses[0], losses


def test_lsa_off_keeps_temperature_and_config_round_trip(batch):
    m = FrameBackbone(FrameBackboneConfig(lsa=False, init_beta=2.0, **TINY))
    loss, _ = m.loss(batch, m(batch))
    loss.backward()
    assert m.soft_argmax.log_beta.grad is None
    torch.testing.assert_close(m.soft_argmax.beta, torch.full((15,), 2.0))
    cfg = m.config
    assert config_from_dict(config_to_dict(cfg)) == cfg
    assert config_to_dict(cfg)["model"] == "frame_backbone"


def test_maps_and_errors(batch):
    m = FrameBackbone(FrameBackboneConfig(**TINY)).eval()
    x = normalize_images(batch["images"][:, -1])
    kp, heat, _ = m.keypoints(x, batch["cameras"])
    assert kp.points.shape == (4, 2, 15, 3)
    with pytest.raises(ValueError, match="images"):
        m.maps(x[:, :1])
    with pytest.raises(ValueError, match="multiples of 16"):
        m.maps(x[..., :24, :24])
    with pytest.raises(ValueError, match="images"):
        m({**batch, "images": batch["images"][:, :, :1]})
    with pytest.raises(ValueError, match="init_beta"):
        FrameBackbone(FrameBackboneConfig(init_beta=0.0, **TINY))
    with pytest.raises(KeyError, match="cameras"):
        m({"images": batch["images"]})
