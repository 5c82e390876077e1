"""egogeom_models.models.egowholebody on a toy FRAME-layout dataset: shapes, left-only, training."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.io import FrameDataset, collate
from egogeom.io.toy import write_toy_dataset
from egogeom_models.models import EgoWholeBody, EgoWholeBodyConfig
from egogeom_models.models.egowholebody import heatmap_cross_entropy
from egogeom_models.models.heatmap2d import gaussian_heatmaps
from egogeom_models.nn import FisheyeViTConfig, TrunkConfig
from egogeom_models.registry import build_model

SMALL = dict(
    trunk=TrunkConfig("resnet18", width=16, blocks=(1, 1, 1)),
    head_hidden=32,
    vit=FisheyeViTConfig(grid=4, patch=8, dim=32, depth=1, heads=2),
)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, n_frames=4, image_size=(64, 48))
    ds = FrameDataset(root, images=True, image_size=(64, 64))
    return collate([ds[i] for i in (0, 3, 5, 10, 12, 15)])  # from 2 sequences x 2 actions


@pytest.mark.parametrize("front_end", ["resnet", "fisheye_vit"])
def test_shapes_and_left_view_only(batch, front_end):
    torch.manual_seed(0)
    m = build_model(EgoWholeBodyConfig(front_end=front_end, **SMALL)).eval()
    assert isinstance(m, EgoWholeBody)
    B = batch["images"].shape[0]
    with torch.no_grad():
        out = m(batch)
    g = 4
    assert out["joints_cam"].shape == (B, 15, 3) and out["uv"].shape == (B, 15, 2)
    assert out["depth"].shape == out["valid"].shape == (B, 15)
    assert out["heatmaps"].shape == out["depthmaps"].shape == (B, 15, g, g)
    assert torch.isfinite(out["joints_cam"]).all()
    torch.testing.assert_close(m.predict_camera(batch, out), out["joints_cam"])
    # the right image and the right camera are never read
    other = dict(batch)
    imgs = batch["images"].clone()
    imgs[:, :, 1] = 255 - imgs[:, :, 1]
    other["images"] = imgs
    other["cameras"] = batch["cameras"].replace(cx=batch["cameras"].cx + torch.tensor([0.0, 5.0]))
    with torch.no_grad():
        torch.testing.assert_close(m(other)["joints_cam"], out["joints_cam"])
        imgs = batch["images"].clone()
        imgs[:, :, 0] = 255 - imgs[:, :, 0]
        assert (m({**batch, "images": imgs})["joints_cam"] - out["joints_cam"]).abs().max() > 0


@pytest.mark.parametrize("front_end", ["resnet", "fisheye_vit"])
def test_loss_decreases_without_nan(batch, front_end):
    torch.manual_seed(0)
    m = EgoWholeBody(EgoWholeBodyConfig(front_end=front_end, **SMALL))
    opt = torch.optim.AdamW(m.parameters(), 3e-3)
    losses = []
    for _ in range(25):
        out = m(batch)
        loss, parts = m.loss(batch, out)
        opt.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)
        opt.step()
        losses.append(parts["loss"])
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.5 * losses[0], losses


def test_z_depth_and_errors(batch):
    m = EgoWholeBody(EgoWholeBodyConfig(depth_kind="z", **SMALL)).eval()
    with torch.no_grad():
        out = m(batch)
    # z depth: the joints' z coordinate is the integrated depth
    torch.testing.assert_close(out["joints_cam"][..., 2], out["depth"], atol=1e-5, rtol=0)
    with pytest.raises(KeyError, match="images"):
        m({"cameras": batch["cameras"]})
    with pytest.raises(ValueError, match="images"):
        m(
            {
                **batch,
                "images": batch["images"][:, :, :, :, :40, :40],
                "cameras": batch["cameras"].resized(40, 40),
            }
        )
    with pytest.raises(ValueError, match="left camera"):
        m({**batch, "cameras": batch["cameras"].resized(32, 32)})
    with pytest.raises(ValueError, match="front_end"):
        EgoWholeBody(EgoWholeBodyConfig(front_end="vit"))  # type: ignore[arg-type]


def test_paper_configuration_builds():
    m = EgoWholeBody(EgoWholeBodyConfig())  # ResNet-50 trunk, 1024 channels into the head
    assert m.trunk.out_channels == 1024 and m.head.net[0].in_channels == 1024


def test_upsampling_head_maps_at_stride_4(batch):
    torch.manual_seed(0)
    m = build_model(EgoWholeBodyConfig(**{**SMALL, "head_upsample": 2})).eval()
    with torch.no_grad():
        out = m(batch)
    B = batch["images"].shape[0]
    assert out["heatmaps"].shape == (B, 15, 16, 16)  # 64 px at stride 4
    assert torch.isfinite(out["joints_cam"]).all() and out["valid"].all()
    # near-flat maps start every joint near the image centre (pixel 31.5 of 64)
    torch.testing.assert_close(out["uv"], torch.full_like(out["uv"], 31.5), atol=1.0, rtol=0.0)


def test_uv_error_counts_inside_joints_only():
    from egogeom_models.models.egowholebody import uv_error

    target = torch.tensor([[[10.0, 20.0], [-1.0, -1.0], [float("nan"), 3.0], [70.0, 5.0]]])
    uv = torch.tensor([[[13.0, 24.0], [5.0, 5.0], [1.0, 1.0], [0.0, 0.0]]], requires_grad=True)
    err = uv_error(uv, target, (64, 48))  # only joint 0 projects inside 64 x 48
    assert torch.isclose(err, torch.tensor(25.0 / 64**2))
    err.backward()
    assert torch.count_nonzero(uv.grad[0, 1:]) == 0 and torch.count_nonzero(uv.grad[0, 0]) == 2
    assert uv_error(uv, torch.full_like(target, -1.0), (64, 48)) == 0


def test_uv_weight_adds_the_2d_term(batch):
    torch.manual_seed(0)
    plain = EgoWholeBody(EgoWholeBodyConfig(**SMALL))
    torch.manual_seed(0)
    with_uv = EgoWholeBody(EgoWholeBodyConfig(**SMALL, uv_weight=2.0))
    assert "cameras" in with_uv.targets
    l0, p0 = plain.loss(batch, plain(batch))
    l1, p1 = with_uv.loss(batch, with_uv(batch))
    assert p1["uv"] > 0 and "uv" not in p0
    torch.testing.assert_close(l1, l0 + 2.0 * torch.tensor(p1["uv"]), rtol=1e-5, atol=1e-7)


def test_2d_targets_are_the_cameras_projection_never_the_stored_placeholder(batch):
    from egogeom_models.base import projected_joints

    b = dict(batch)
    gt = b["joints_cam"].clone()
    gt[:, -1, 0, 3] = torch.tensor([0.0, 0.0, -1.0])  # straight behind the left lens
    b["joints_cam"] = gt
    stored = b["joints_2d"].clone()
    stored[:, -1, 0, 3] = 0.0  # what a FRAME file holds for a joint that does not project
    b["joints_2d"] = stored
    uv = projected_joints(b)
    assert uv.shape == gt[:, -1, ..., :2].shape
    assert torch.isnan(uv[:, 0, 3]).all()
    ok = torch.isfinite(uv).all(-1)
    want, _ = b["cameras"].project(gt[:, -1])
    torch.testing.assert_close(uv[ok], want[ok])
    # the uv term ignores the joint that does not project, whatever its stored pixels
    torch.manual_seed(0)
    m = EgoWholeBody(EgoWholeBodyConfig(**SMALL, uv_weight=1.0))
    out = m(b)
    _, parts = m.loss(b, out)
    b2 = {**b, "joints_2d": torch.full_like(stored, 5.0)}
    _, parts2 = m.loss(b2, out)
    assert parts["uv"] == parts2["uv"]


def test_pose_branch_starts_as_the_heatmap_joint_and_can_take_over(batch):
    """At initialisation the blend is sigmoid(3) x the heatmap joint (branch at the origin).
    Training the branch alone (trunk and heatmap head frozen) moves the joints onto a target
    the frozen heatmap joints are far from: the gate learns to hand them to the branch."""
    torch.manual_seed(0)
    plain = build_model(EgoWholeBodyConfig(**SMALL))
    m = build_model(EgoWholeBodyConfig(**SMALL, pose_branch=True, branch_hidden=16))
    m.load_state_dict(plain.state_dict(), strict=False)
    with torch.no_grad():
        g0 = torch.sigmoid(torch.tensor(3.0))
        torch.testing.assert_close(
            m(batch)["joints_cam"], g0 * plain(batch)["joints_cam"], rtol=1e-4, atol=1e-6
        )
    target = torch.tensor([0.1, 0.0, -0.4]).expand_as(batch["joints_cam"][:, -1, 0])
    params = list(m.branch.parameters())
    for p in m.parameters():
        p.requires_grad_(any(p is q for q in params))
    start = float((m(batch)["joints_cam"] - target).norm(dim=-1).mean())
    opt = torch.optim.Adam(params, lr=1e-2)
    for _ in range(200):
        err = (m(batch)["joints_cam"] - target).norm(dim=-1).mean()
        opt.zero_grad()
        err.backward()
        opt.step()
    assert start > 0.3 and float(err) < 0.1 * start
    with pytest.raises(ValueError, match="pose_branch"):
        EgoWholeBody(EgoWholeBodyConfig(**SMALL, front_end="fisheye_vit", pose_branch=True))


def test_skip_head_maps_at_stride_4_and_ce_term(batch):
    """head_skips gives 16 x 16 maps at 64 px (stride 4); the cross-entropy term is finite, is
    added to the loss with its weight, and is the smallest for maps peaked at the target."""
    torch.manual_seed(0)
    cfg = EgoWholeBodyConfig(**SMALL, head_skips=True, heatmap_ce_weight=0.5, uv_weight=1.0)
    m = build_model(cfg)
    out = m(batch)
    assert out["heatmaps"].shape[-2:] == (16, 16) and torch.isfinite(out["joints_cam"]).all()
    loss, parts = m.loss(batch, out)
    assert math.isfinite(parts["ce"]) and parts["ce"] > 0
    plain, _ = build_model(dataclasses.replace(cfg, heatmap_ce_weight=0.0)).loss(batch, out)
    torch.testing.assert_close(loss, plain + 0.5 * parts["ce"], rtol=1e-5, atol=1e-6)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)
    # the term is least for the target's own Gaussian, more for one 3 cells away
    target = torch.tensor([[[20.0, 30.0], [float("nan"), 0.0]]])  # joint 1 does not project

    def dist(uv):
        g = gaussian_heatmaps(uv, (16, 16), (64, 64), 1.0) + 1e-9
        return g / g.sum((-2, -1), keepdim=True)

    at = heatmap_cross_entropy(dist(target.nan_to_num()), target, (64, 64), 1.0)
    off = heatmap_cross_entropy(dist(target.nan_to_num() + 12.0), target, (64, 64), 1.0)
    assert at < off
    with pytest.raises(ValueError, match="head_skips"):
        EgoWholeBody(EgoWholeBodyConfig(**SMALL, front_end="fisheye_vit", head_skips=True))


@given(st.integers(0, 2**31 - 1), st.floats(0.5, 3.0))
@settings(max_examples=20, deadline=None)
def test_heatmap_cross_entropy_equals_the_materialised_gaussian_targets(seed, sigma):
    # the separable computation equals the cross-entropy to the (h, w) Gaussian maps normalised
    # over the grid, border truncation, non-projecting and outside joints included
    from egogeom_models.models.egowholebody import _inside

    g = torch.Generator().manual_seed(seed)
    probs = torch.softmax(torch.randn(3, 5, 12 * 10, generator=g, dtype=torch.float64), -1)
    probs = probs.reshape(3, 5, 10, 12)
    target = torch.rand(3, 5, 2, generator=g, dtype=torch.float64) * 60 - 6  # some outside
    target[0, 1] = float("nan")
    inside = _inside(target, (48, 40))
    maps = gaussian_heatmaps(target, (12, 10), (48, 40), sigma, valid=inside)
    maps = maps / maps.sum((-2, -1), keepdim=True).clamp_min(1e-12)
    ce = -(maps * probs.log()).sum((-2, -1))
    want = (ce * inside).sum() / inside.sum().clamp_min(1)
    got = heatmap_cross_entropy(probs, target, (48, 40), sigma)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
