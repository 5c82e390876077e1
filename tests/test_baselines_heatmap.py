"""EgoGlass / UnrealEgo baselines: heatmap targets, lifting autoencoder and losses, stages."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import assume, given
from hypothesis import strategies as st

from egogeom.io import FrameDataset, collate
from egogeom.io.toy import write_toy_dataset
from egogeom.keypoints import cells_to_pixels
from egogeom.skeleton import MO2CAP2
from egogeom_models.models import (
    EgoGlass,
    EgoGlassConfig,
    UnrealEgo,
    UnrealEgoConfig,
    egoglass_config,
    unrealego_config,
)
from egogeom_models.models.heatmap2d import gaussian_heatmaps, heatmap_mse, heatmaps_to_pixels
from egogeom_models.models.lifting import (
    LiftingAutoencoder,
    LiftingConfig,
    bone_cosine_loss,
    lifting_loss,
    mpjpe,
)
from egogeom_models.registry import build_model, config_from_dict, config_to_dict

torch.set_num_threads(1)

CONFIGS = {"egoglass": egoglass_config, "unrealego": unrealego_config}
BONES = MO2CAP2.bones


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, n_frames=4, image_size=(64, 48))
    ds = FrameDataset(root, images=True, image_size=(64, 48))  # the tiny preset size
    return collate([ds[i] for i in (0, 5, 10, 15)])


# ---------------------------------------------------------------------------------- targets
@given(
    u=st.floats(-0.5, 255.49),
    v=st.floats(-0.5, 255.49),
    sigma=st.floats(0.5, 3.0),
)
def test_target_peaks_at_the_joints_pixel(u, v, sigma):
    s = 4.0  # 256 px image, 64 cells
    cx, cy = (u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5
    assume(abs(cx - round(cx)) < 0.49 and abs(cy - round(cy)) < 0.49)  # no ties
    maps = gaussian_heatmaps(
        torch.tensor([[u, v]], dtype=torch.float64), (64, 64), (256, 256), sigma
    )
    assert maps.shape == (1, 64, 64)
    row, col = divmod(int(maps[0].argmax()), 64)
    # the peak cell is the one whose pixel interval [j s - 0.5, (j + 1) s - 0.5) holds the joint
    assert col == math.floor((u + 0.5) / s) and row == math.floor((v + 0.5) / s)
    assert maps.max() <= 1.0 and maps.min() >= 0.0


def test_target_matches_pixel_space_reference():
    # Independent reference in pixels: cell centres at (j + 0.5) s - 0.5, distances / s.
    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.5, 127.5, (3, 5, 2))
    W, H, w, h, sigma = 128, 96, 32, 24, 1.3
    got = gaussian_heatmaps(torch.from_numpy(uv), (w, h), (W, H), sigma).numpy()
    sx, sy = W / w, H / h
    uc = (np.arange(w) + 0.5) * sx - 0.5
    vc = (np.arange(h) + 0.5) * sy - 0.5
    du = (uc[None, None, None, :] - uv[..., 0, None, None]) / sx
    dv = (vc[None, None, :, None] - uv[..., 1, None, None]) / sy
    ref = np.exp(-(du**2 + dv**2) / (2 * sigma**2))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    # a joint on a cell centre peaks at exactly 1
    centre = cells_to_pixels(torch.tensor([[7.0, 3.0]], dtype=torch.float64), (w, h), (W, H))
    m = gaussian_heatmaps(centre, (w, h), (W, H), sigma)
    assert float(m[0, 3, 7]) == 1.0


def test_target_invalid_and_nonfinite_give_zero_maps_and_finite_grads():
    uv = torch.tensor([[10.0, 20.0], [float("nan"), 3.0], [5.0, float("inf")]], requires_grad=True)
    valid = torch.tensor([False, True, True])
    maps = gaussian_heatmaps(uv, (16, 16), (64, 64), 1.0, valid=valid)
    assert (maps == 0).all()
    maps2 = gaussian_heatmaps(uv, (16, 16), (64, 64), 1.0)
    assert maps2[0].max() > 0.5 and (maps2[1:] == 0).all()
    maps2.sum().backward()
    assert torch.isfinite(uv.grad).all() and (uv.grad[1:] == 0).all()
    with pytest.raises(ValueError, match="uv"):
        gaussian_heatmaps(torch.zeros(3), (16, 16), (64, 64))
    with pytest.raises(ValueError, match="sigma"):
        gaussian_heatmaps(torch.zeros(2, 2), (16, 16), (64, 64), sigma=0.0)


def test_target_gradcheck():
    uv = torch.tensor([[10.3, 20.7], [40.1, 3.9]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: gaussian_heatmaps(x, (16, 12), (64, 48), 1.5), (uv,))


def test_soft_argmax_readout_recovers_target_pixels():
    uv = torch.tensor([[[25.3, 30.8], [38.0, 22.2]]], dtype=torch.float64)
    maps = gaussian_heatmaps(uv, (16, 16), (64, 64), 1.0)
    # the log of a Gaussian is a quadratic: softmax(beta=1) of it is the Gaussian again, whose
    # mean is the joint (far from the borders)
    got = heatmaps_to_pixels(maps.clamp_min(1e-300).log(), (64, 64), beta=1.0)
    torch.testing.assert_close(got, uv, atol=1e-6, rtol=0)


def test_heatmap_mse_weights():
    a, b = torch.zeros(2, 3, 4, 4), torch.ones(2, 3, 4, 4)
    b[:, 1] = 3.0
    assert float(heatmap_mse(a, b)) == pytest.approx((1 + 9 + 1) / 3)
    w = torch.tensor([1.0, 0.0, 1.0])
    assert float(heatmap_mse(a, b, w)) == pytest.approx(1.0)
    assert float(heatmap_mse(a, b, torch.zeros(3))) == 0.0


# ---------------------------------------------------------------------------------- losses
joints_st = st.lists(st.floats(-1.0, 1.0), min_size=45, max_size=45).map(
    lambda x: torch.tensor(x, dtype=torch.float64).view(15, 3)
)


@given(target=joints_st, scale=st.floats(0.2, 5.0), shift=st.floats(-2, 2))
def test_bone_cosine_zero_for_ground_truth_and_same_directions(target, scale, shift):
    # bones of length 0 have cosine 0 by definition: keep them away
    idx = torch.tensor(BONES)
    assume(bool(((target[idx[:, 1]] - target[idx[:, 0]]).norm(dim=-1) > 1e-3).all()))
    assert float(bone_cosine_loss(target, target, BONES)) == pytest.approx(0.0, abs=1e-12)
    # scaled about a point and shifted: same bone directions, still 0 (lengths do not count)
    moved = scale * (target - target[0]) + target[0] + shift
    assert float(bone_cosine_loss(moved, target, BONES)) == pytest.approx(0.0, abs=1e-10)


@given(target=joints_st, joint=st.integers(1, 14), d=st.floats(0.05, 1.0))
def test_bone_cosine_positive_otherwise(target, joint, d):
    pred = target.clone()
    parent = MO2CAP2.parents[joint]
    bone = target[joint] - target[parent]
    assume(float(bone.norm()) > 1e-2)
    # move the joint perpendicular to its bone: that bone's direction changes
    perp = torch.linalg.cross(bone, torch.tensor([0.3, -0.7, 0.5], dtype=torch.float64))
    assume(float(perp.norm()) > 1e-3)
    pred[joint] = target[joint] + d * perp / perp.norm()
    assert float(bone_cosine_loss(pred, target, BONES)) > 0.0
    assert float(bone_cosine_loss(-target, target, BONES)) > 1.0  # all bones reversed: 2 each


def test_bone_cosine_and_mpjpe_grads():
    torch.manual_seed(0)
    t = torch.randn(2, 15, 3, dtype=torch.float64)
    p = (t + 0.1 * torch.randn_like(t)).requires_grad_()
    assert torch.autograd.gradcheck(lambda x: bone_cosine_loss(x, t, BONES), (p,))
    assert torch.autograd.gradcheck(lambda x: mpjpe(x, t), (p,))
    # zero-length bones and zero errors: finite (zero) gradients, no NaN
    z = torch.zeros(1, 15, 3, dtype=torch.float64, requires_grad=True)
    (bone_cosine_loss(z, torch.zeros(1, 15, 3), BONES) + mpjpe(z, torch.zeros(1, 15, 3))).backward()
    assert torch.isfinite(z.grad).all()
    ref = (p - t).norm(dim=-1).mean()
    torch.testing.assert_close(mpjpe(p, t), ref)


# ---------------------------------------------------------------------------------- autoencoder
def test_autoencoder_two_decoders_and_reconstruction_learns():
    torch.manual_seed(0)
    cfg = LiftingConfig(enc_channels=(16, 32), fc_hidden=64, latent=20)
    ae = LiftingAutoencoder(2, 15, (16, 12), cfg)
    uv = torch.rand(8, 2, 15, 2) * torch.tensor([64.0, 48.0])
    maps = gaussian_heatmaps(uv, (16, 12), (64, 48), 1.0)
    out = ae(maps)
    assert out.joints.shape == (8, 15, 3)
    assert out.recon.shape == maps.shape == (8, 2, 15, 12, 16)
    assert out.latent.shape == (8, 20)
    opt = torch.optim.Adam([*ae.encoder.parameters(), *ae.heatmap_decoder.parameters()], 3e-3)
    first = None
    for _ in range(60):
        rec = heatmap_mse(ae(maps).recon, maps)
        first = float(rec.detach()) if first is None else first
        opt.zero_grad()
        rec.backward()
        opt.step()
    assert float(heatmap_mse(ae(maps).recon, maps).detach()) < 0.5 * first
    # full lifting loss: weighted sum of its parts
    target = torch.randn(8, 15, 3)
    o = ae(maps)
    total, parts = lifting_loss(o.joints, target, o.recon, maps, BONES, cfg)
    expect = parts["mpjpe"] + cfg.w_cos * parts["bone_cos"] + cfg.w_recon * parts["recon"]
    torch.testing.assert_close(total, expect)
    with pytest.raises(ValueError, match="heatmaps"):
        ae(maps[..., :8])
    with pytest.raises(ValueError, match="divisible"):
        LiftingAutoencoder(2, 15, (18, 12), cfg)


# ---------------------------------------------------------------------------------- models
@pytest.mark.parametrize("name", ["egoglass", "unrealego"])
def test_paper_size_shapes_at_256(name):
    torch.manual_seed(0)
    m = build_model(CONFIGS[name]("paper")).eval()
    b = {"images": torch.randint(0, 256, (1, 1, 2, 3, 256, 256), dtype=torch.uint8)}
    with torch.no_grad():
        out = m(b)
    assert out["heatmaps"].shape == out["recon"].shape == (1, 2, 15, 64, 64)
    assert m.predict_camera(b, out).shape == (1, 15, 3)
    assert out["latent"].shape == (1, 20)


@pytest.mark.parametrize("name", ["egoglass", "unrealego"])
def test_tiny_shapes_registry_and_views(name, batch):
    torch.manual_seed(0)
    cfg = CONFIGS[name]("tiny")
    assert config_from_dict(config_to_dict(cfg)) == cfg
    assert config_to_dict(cfg)["model"] == name
    m = build_model(cfg).eval()
    assert isinstance(m, EgoGlass if name == "egoglass" else UnrealEgo)
    B = batch["images"].shape[0]
    with torch.no_grad():
        out = m(batch)
        pred = m.predict_camera(batch, out)
    assert out["heatmaps"].shape == (B, 2, 15, 12, 16)
    assert pred.shape == (B, 15, 3) and torch.isfinite(pred).all()
    # EgoGlass: one network per view (the right image never reaches the left heatmaps);
    # UnrealEgo: stereo concatenation (it does)
    imgs = batch["images"].clone()
    imgs[:, :, 1] = 255 - imgs[:, :, 1]
    with torch.no_grad():
        other = m({**batch, "images": imgs})["heatmaps"]
    left_changed = float((other[:, 0] - out["heatmaps"][:, 0]).abs().max())
    if name == "egoglass":
        assert left_changed == 0.0
    else:
        assert left_changed > 0.0
    assert float((other[:, 1] - out["heatmaps"][:, 1]).abs().max()) > 0.0


@pytest.mark.parametrize("name", ["egoglass", "unrealego"])
@pytest.mark.parametrize("stage", ["heatmap", "lifting", "joint"])
def test_loss_decreases_in_each_stage(name, stage, batch):
    torch.manual_seed(0)
    m = build_model(CONFIGS[name]("tiny", stage=stage))
    m.train()
    trainable = [p for p in m.parameters() if p.requires_grad]
    frozen = {"heatmap": m.lifter, "lifting": m.heatmap}.get(stage)
    if frozen is not None:
        assert not any(p.requires_grad for p in frozen.parameters())
        before = {k: v.clone() for k, v in frozen.state_dict().items()}
    if stage == "lifting":
        assert not m.heatmap.training and m.lifter.training
    opt = torch.optim.AdamW(trainable, 3e-3)
    losses = []
    for _ in range(30):
        out = m(batch)
        loss, parts = m.loss(batch, out)
        opt.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in trainable if p.grad is not None)
        opt.step()
        losses.append(parts["loss"])
    assert set(parts) >= {"loss", "mpjpe_mm"}
    assert ("heatmap" in parts) == (stage != "lifting")
    assert ("recon" in parts and "bone_cos" in parts) == (stage != "heatmap")
    assert all(math.isfinite(v) for v in losses)
    assert losses[-1] < 0.7 * losses[0], losses
    if frozen is not None:  # weights and BatchNorm statistics untouched
        for k, v in frozen.state_dict().items():
            torch.testing.assert_close(v, before[k], rtol=0, atol=0)


def test_stage_two_loads_stage_one_heatmaps(batch, tmp_path):
    torch.manual_seed(0)
    s1 = build_model(unrealego_config("tiny", stage="heatmap"))
    for p in s1.heatmap.parameters():  # non-trivial weights
        p.data.add_(0.01 * torch.randn_like(p))
    path = tmp_path / "last.pt"
    torch.save({"model": s1.state_dict(), "config_json": "{}"}, path)
    s2 = build_model(unrealego_config("tiny", stage="lifting", heatmap_weights=str(path)))
    s1.eval(), s2.train()
    with torch.no_grad():
        torch.testing.assert_close(s2(batch)["heatmaps"], s1(batch)["heatmaps"])
    torch.save({"lifter.x": torch.zeros(1)}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="heatmap"):
        build_model(
            unrealego_config("tiny", stage="lifting", heatmap_weights=str(tmp_path / "bad.pt"))
        )
    with pytest.raises(FileNotFoundError):
        build_model(unrealego_config("tiny", heatmap_weights=str(tmp_path / "none.pt")))


def test_errors(batch):
    with pytest.raises(ValueError, match="stage"):
        EgoGlass(EgoGlassConfig(stage="both"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="jointset"):
        UnrealEgo(UnrealEgoConfig(num_joints=14))
    m = build_model(egoglass_config("cpu"))  # 96 px model, 64 x 48 images
    with pytest.raises(ValueError, match="heatmap_size"):
        m(batch)
    with pytest.raises(ValueError, match="images"):
        build_model(egoglass_config("tiny"))({"images": batch["images"][:, :, :1]})
    with pytest.raises(KeyError, match="images"):
        m({})


@pytest.mark.parametrize("name", ["egoglass", "unrealego"])
def test_heatmap_targets_skip_joints_the_camera_cannot_project(name, batch):
    m = build_model(CONFIGS[name]("tiny"))
    b = dict(batch)
    gt = b["joints_cam"].clone()
    gt[:, -1, :, 2] = torch.tensor([0.0, 0.0, -1.0])  # behind both lenses
    b["joints_cam"] = gt
    b["joints_2d"] = torch.zeros_like(b["joints_2d"])  # the stored placeholder
    like = torch.zeros(1)
    maps = m.heatmap_targets(b, like)
    assert maps[:, :, 2].abs().max() == 0  # no Gaussian at the (0, 0) corner
    assert maps[:, :, 0].amax((-1, -2)).min() > 0.3  # joints that project keep theirs
