"""EgoPoseFormer-style model: FPN, deformable stereo sampling through fisheye cameras, frames,
invariances, deep supervision, training."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom import se3
from egogeom.cameras import KannalaBrandt
from egogeom.io import FrameDataset, collate
from egogeom.io.toy import write_toy_dataset
from egogeom_models.models.deformable import (
    DeformableStereoAttention,
    anchor_pixels,
    sample_views,
)
from egogeom_models.models.egoposeformer import (
    EgoPoseFormer,
    EgoPoseFormerConfig,
    egoposeformer_config,
)
from egogeom_models.nn.fpn import FPNConfig, LightFPN
from egogeom_models.nn.pretrained import load_pretrained
from egogeom_models.nn.trunk import TrunkConfig
from egogeom_models.registry import build_model, config_from_dict, config_to_dict

torch.set_num_threads(1)
DT = torch.float64
W = H = 64  # image size of the constructed cameras
S = 4  # feature stride


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, image_size=(64, 64), n_frames=3)
    ds = FrameDataset(root, images=True, window=1, dtype=torch.float64)
    return collate([ds[i] for i in range(4)])


def _model(frame: str, seed: int = 0, **changes) -> EgoPoseFormer:
    torch.manual_seed(seed)
    m = EgoPoseFormer(egoposeformer_config("tiny", frame=frame, **changes)).double()
    # offsets start at zero (the refiner returns its proposal); give them weights so that the
    # output depends on where the anchors live (an identity refiner is trivially invariant)
    # (sampling offsets and attention weights too: they are where anchor coordinates enter)
    for layer in m.refiner:
        torch.nn.init.normal_(layer.offset.weight, std=0.1)
        torch.nn.init.normal_(layer.offset.bias, std=0.05)
        torch.nn.init.normal_(layer.cross.offsets.weight, std=0.3)
        torch.nn.init.normal_(layer.cross.weights.weight, std=0.3)
    return m.eval()


def _wide_kb(theta_limit: float = math.pi) -> KannalaBrandt:
    """(1, 2) batch of 64 x 64 KB cameras seeing ~210 degrees (f = 16 px: 100 deg -> r ~ 28 px)."""
    K = torch.tensor([[[16.0, 0.0, 31.3], [0.0, 16.2, 31.8], [0.0, 0.0, 1.0]]], dtype=DT)
    K = torch.stack([K[0], K[0] + torch.tensor([[0.3, 0, -0.4], [0, 0.1, 0.5], [0, 0, 0]])])
    d = torch.tensor([[0.01, -0.003, 0.0005, -0.0001], [0.005, -0.001, 0.0, 0.0]], dtype=DT)
    return KannalaBrandt.from_K_d(K[None], d[None], W, H, theta_limit=theta_limit)


def _kb_reference(cam_K, k, p):
    """Closed-form KB projection of one camera-frame point (independent of egogeom)."""
    x, y, z = (float(c) for c in p)
    r = math.hypot(x, y)
    th = math.atan2(r, z)
    dth = th * (1 + k[0] * th**2 + k[1] * th**4 + k[2] * th**6 + k[3] * th**8)
    mx, my = dth * x / r, dth * y / r
    return cam_K[0][0] * mx + cam_K[0][1] * my + cam_K[0][2], cam_K[1][1] * my + cam_K[1][2]


def _coord_features(dim: int = 8) -> torch.Tensor:
    """(1, 2, dim, 16, 16) maps whose channels (2c, 2c+1) hold each cell centre's pixel (u, v)."""
    h = w = W // S
    j = torch.arange(w, dtype=DT)
    i = torch.arange(h, dtype=DT)
    u = ((j + 0.5) * S - 0.5)[None].expand(h, w)
    v = ((i + 0.5) * S - 0.5)[:, None].expand(h, w)
    uv = torch.stack([u, v]).repeat(dim // 2, 1, 1)
    return uv[None, None].expand(1, 2, dim, h, w).clone()


def _rig() -> torch.Tensor:
    """(1, 2, 4, 4) T_cam_X: view 0 = X, view 1 rotated and 8 cm to the side."""
    T1 = se3.from_Rt(
        se3.exp_so3(torch.tensor([0.05, -0.2, 0.03], dtype=DT)),
        torch.tensor([-0.08, 0.01, 0.0], dtype=DT),
    )
    return torch.stack([torch.eye(4, dtype=DT), T1])[None]


def _identity_attention(dim: int = 8, heads: int = 4, points: int = 3) -> DeformableStereoAttention:
    att = DeformableStereoAttention(dim, 2, heads, points).double()
    with torch.no_grad():
        att.offsets.weight.zero_()
        att.offsets.bias.zero_()  # zero offsets: every point at the anchor's projection
        for lin in (att.value, att.out):
            lin.weight.copy_(torch.eye(dim, dtype=DT))
            lin.bias.zero_()
    return att


# anchors in X = view 0's camera frame: near the axis, 60 deg, and 100 deg off-axis (behind z = 0)
_ANCHORS = torch.tensor(
    [
        [0.05, 0.1, 1.0],
        [0.5 * math.sin(math.radians(60)), 0.0, 0.5 * math.cos(math.radians(60))],
        [0.0, 0.7 * math.sin(math.radians(100)), 0.7 * math.cos(math.radians(100))],
    ],
    dtype=DT,
)[None]


# ------------------------------------------------------------------------------ sampling
def test_anchor_projection_matches_closed_form_kb_past_90_degrees():
    cams = _wide_kb()
    T = _rig()
    uv, ok = anchor_pixels(_ANCHORS, cams, T)
    assert uv.shape == (1, 2, 3, 2) and ok.all()
    assert _ANCHORS[0, 2, 2] < 0  # the third anchor is behind the image plane
    for v in range(2):
        K, k = cams.K[0, v].tolist(), cams.k[0, v].tolist()
        for q in range(3):
            p = se3.transform_points(T[0, v], _ANCHORS[0, q : q + 1])[0]
            ref = _kb_reference(K, k, p)
            assert uv[0, v, q].tolist() == pytest.approx(ref, abs=1e-9)


def test_deformable_sampling_reads_the_feature_at_the_projection():
    cams = _wide_kb()
    T = _rig()
    feats = _coord_features()
    att = _identity_attention()
    query = torch.randn(1, 3, 8, dtype=DT)
    loc, ok = att.sampling_locations(query, _ANCHORS, cams, T, (16, 16))
    uv, _ = cams.project(se3.transform_points(T, _ANCHORS[:, None]))
    assert loc.shape == (1, 2, 3, 4, 3, 2) and ok.all()
    torch.testing.assert_close(loc, uv[:, :, :, None, None].expand_as(loc), atol=0, rtol=0)
    # bilinear reads of a linear map are exact away from its border half-cell: the feature read
    # is the projected pixel itself
    assert ((uv > 1.5) & (uv < W - 2.5)).all()
    read = sample_views(feats, uv, W, H)  # (1, 2, 3, 8)
    torch.testing.assert_close(read[..., :2], uv, atol=1e-9, rtol=0)
    # the whole module: value/out identity, uniform weights over 2 views x 3 points
    out, _, _ = att(query, _ANCHORS, feats, cams, T)
    expect = uv.mean(1)  # (1, 3, 2): the mean of the two views' projections
    torch.testing.assert_close(out, expect.repeat(1, 1, 4), atol=1e-9, rtol=0)


def test_samples_are_zero_outside_the_field_of_view():
    # both views' FOV capped at 110 deg, below the second anchor's ~132 deg; without the cap
    # that ray projects validly but off the image
    cams = _wide_kb(theta_limit=math.radians(110))
    T = _rig()
    far = torch.tensor(
        [[0.0, 0.0, 1.0], [0.8 * math.sin(2.3), 0.0, 0.8 * math.cos(2.3)]], dtype=DT
    )[None]
    _, ok = anchor_pixels(far, cams, T)
    assert ok[0, :, 0].all() and not ok[0, :, 1].any()
    unlimited = _wide_kb()
    uv, ok_u = anchor_pixels(far, unlimited, T)
    assert not ok_u[0, 0, 1] and not unlimited.in_image(uv)[0, 0, 1]  # valid ray, off the image
    att = _identity_attention()
    feats = _coord_features() + 100.0  # no zero features anywhere
    out, loc, ok = att(torch.randn(1, 2, 8, dtype=DT), far, feats, cams, T)
    assert (out[0, 1] == 0).all()  # nothing sampled for the out-of-view joint
    assert (out[0, 0].abs() > 1).all()
    # a point valid in view 0 only (view 1 capped at 60 deg) contributes from view 0: half of
    # the uniform weight
    cams = _wide_kb(theta_limit=torch.tensor([[math.pi, math.radians(60)]], dtype=DT))
    one = torch.tensor([[[0.0, 0.7 * math.sin(1.4), 0.7 * math.cos(1.4)]]], dtype=DT)
    uv1, ok1 = anchor_pixels(one, cams, T)
    assert ok1[0, 0, 0] and not ok1[0, 1, 0]
    out1, _, _ = att(torch.randn(1, 1, 8, dtype=DT), one, feats, cams, T)
    read = sample_views(feats, uv1, W, H)[0, 0, 0]
    torch.testing.assert_close(out1[0, 0], 0.5 * read, atol=1e-9, rtol=0)
    # offsets that push samples off the image are zeroed too
    with torch.no_grad():
        att.offsets.bias.fill_(100.0)  # 400 px: far outside
    out2, _, ok2 = att(torch.randn(1, 2, 8, dtype=DT), far, feats, cams, T)
    assert not ok2.any() and (out2 == 0).all()


def test_deformable_attention_gradcheck():
    torch.manual_seed(0)
    att = DeformableStereoAttention(4, 2, 2, 2).double()
    with torch.no_grad():
        att.offsets.weight.zero_()  # keep sample locations fixed (bilinear kinks at cell edges)
        torch.nn.init.normal_(att.weights.weight, std=0.5)
    cams = _wide_kb()
    T = _rig()
    feats = torch.randn(1, 2, 4, 16, 16, dtype=DT, requires_grad=True)
    query = torch.randn(1, 3, 4, dtype=DT, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda q, f: att(q, _ANCHORS, f, cams, T)[0], (query, feats), eps=1e-6, atol=1e-6
    )


# ------------------------------------------------------------------------------ model
def test_fpn_shapes_and_local_weights(tmp_path):
    import torchvision

    fpn = LightFPN(FPNConfig(TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)), 1, 16))
    assert fpn(torch.randn(2, 3, 64, 96)).shape == (2, 16, 16, 24)
    with pytest.raises(ValueError, match="multiples of 4"):
        fpn(torch.randn(1, 3, 50, 64))
    # sides that are not multiples of 32 are padded at the bottom/right and cropped back: the
    # same features as padding by hand, so the top-left pixel grid is unchanged
    fpn.eval()
    img = torch.randn(1, 3, 48, 68)
    out = fpn(img)
    assert out.shape == (1, 16, 12, 17)
    by_hand = fpn(torch.nn.functional.pad(img, (0, 28, 0, 16)))[..., :12, :17]
    torch.testing.assert_close(out, by_hand)
    torch.manual_seed(1)
    ref = torchvision.models.resnet18(weights=None)
    path = tmp_path / "r18.pt"
    torch.save(ref.state_dict(), path)
    full = LightFPN(FPNConfig(TrunkConfig("resnet18", weights=str(path))))
    assert not torch.equal(full.layer4[1].conv2.weight, ref.layer4[1].conv2.weight)  # not read yet
    assert load_pretrained(full) == [f"LightFPN: {path} ({path})"]  # one entry: the inner trunk too
    torch.testing.assert_close(full.layer4[1].conv2.weight, ref.layer4[1].conv2.weight)
    torch.testing.assert_close(full.trunk.layer1[0].conv1.weight, ref.layer1[0].conv1.weight)


@pytest.mark.parametrize("frame", ["L", "M", "F"])
def test_output_shapes_and_registry(batch, frame):
    m = _model(frame)
    out = m(batch)
    B, J, cfg = 4, 15, m.config
    assert out["joints_frame"].shape == (B, J, 3)
    assert out["layers_frame"].shape == (B, 1 + cfg.layers, J, 3)
    assert out["T_cam_frame"].shape == (B, 2, 4, 4)
    assert out["sampling_uv"].shape == (B, 2, J, cfg.heads, cfg.points, 2)
    pred = m.predict_camera(batch, out)
    assert pred.shape == (B, J, 3) and torch.isfinite(pred).all()
    # the proposal template projects into both views of an untrained model
    assert out["sampling_valid"].float().mean() > 0.5
    # registry round trip
    cfg2 = config_from_dict(config_to_dict(m.config))
    assert cfg2 == m.config and type(build_model(cfg2)) is EgoPoseFormer


def test_frames_follow_from_the_rig_and_tracked_pose(batch):
    m = _model("F")
    out = m(batch)
    T_wm = batch["T_world_middle_tracked"][:, -1]
    T_mc = batch["T_middle_cam"]
    # F -> camera v, composed independently: inv(T_world_cam_v) @ T_world_F
    from egogeom import frames

    T_wf = frames.floor_frame(T_wm, "y", 0.0, check=False)
    ref = se3.inverse(T_wm[:, None] @ T_mc) @ T_wf[:, None]
    # (toy poses were stored in float32: rigid to ~1e-8 only)
    torch.testing.assert_close(out["T_cam_frame"], ref, atol=1e-7, rtol=0)


def _moved(batch, G):
    """The batch with world, GT and tracked poses moved by G (camera-frame data unchanged)."""
    b = dict(batch)
    for k in ("T_world_middle_tracked", "T_world_middle"):
        b[k] = G @ batch[k]
    for k in ("T_world_cam_tracked", "T_world_cam"):
        b[k] = G @ batch[k]
    b["joints_world"] = se3.transform_points(G, batch["joints_world"])
    return b


_BASE: dict[str, torch.Tensor] = {}


def _pred(batch, frame):
    m = _MODELS.setdefault(frame, _model(frame))
    with torch.no_grad():
        return m.predict_camera(batch, m(batch))


_MODELS: dict[str, EgoPoseFormer] = {}


@settings(max_examples=20)
@given(
    yaw=st.floats(-math.pi, math.pi),
    tx=st.floats(-5, 5),
    tz=st.floats(-5, 5),
)
def test_floor_frame_invariant_to_yaw_and_horizontal_motion(batch, yaw, tx, tz):
    if "F" not in _BASE:
        _BASE["F"] = _pred(batch, "F")
    G = se3.from_Rt(
        se3.exp_so3(torch.tensor([0.0, yaw, 0.0], dtype=DT)), torch.tensor([tx, 0.0, tz], dtype=DT)
    )
    torch.testing.assert_close(_pred(_moved(batch, G), "F"), _BASE["F"], atol=1e-9, rtol=0)


def test_floor_frame_sees_height_and_tilt(batch):
    # the property above is not vacuous: F outputs change with a vertical shift or a tilt
    base = _pred(batch, "F")
    for G in (
        se3.from_Rt(torch.eye(3, dtype=DT), torch.tensor([0.0, 0.3, 0.0], dtype=DT)),
        se3.from_Rt(se3.exp_so3(torch.tensor([0.3, 0.0, 0.0], dtype=DT)), torch.zeros(3, dtype=DT)),
    ):
        assert (_pred(_moved(batch, G), "F") - base).abs().max() > 1e-3
    # and the frames give different predictions for the same weights
    assert (_pred(batch, "L") - base).abs().max() > 1e-4


@settings(max_examples=15)
@given(
    aa=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    t=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    frame=st.sampled_from(["L", "M"]),
)
def test_camera_and_middle_frames_invariant_to_any_world_motion(batch, aa, t, frame):
    if frame not in _BASE:
        _BASE[frame] = _pred(batch, frame)
    G = se3.from_Rt(se3.exp_so3(torch.tensor(aa, dtype=DT)), torch.tensor(t, dtype=DT))
    torch.testing.assert_close(_pred(_moved(batch, G), frame), _BASE[frame], atol=1e-9, rtol=0)


def test_deep_supervision_one_loss_per_layer(batch):
    m = _model("F", proposal_weight=0.5)
    out = m(batch)
    total, parts = m.loss(batch, out)
    per = m.layer_losses(batch, out)
    assert per.shape == (1 + m.config.layers,)
    names = ["loss_proposal"] + [f"loss_layer{i}" for i in range(1, m.config.layers + 1)]
    assert [k for k in parts if k.startswith("loss_")] == names
    target = se3.transform_points(out["T_frame_L"], batch["joints_cam"][:, -1, 0])
    for i, name in enumerate(names):
        ref = (out["layers_frame"][:, i] - target).square().mean()
        assert parts[name] == pytest.approx(float(ref.detach()), rel=1e-9)
    per = per.detach()
    assert float(total.detach()) == pytest.approx(
        0.5 * float(per[0]) + float(per[1:].sum()), rel=1e-9
    )
    # every layer's own loss reaches its own offset head
    for i, layer in enumerate(m.refiner, 1):
        m.zero_grad()
        m.layer_losses(batch, m(batch))[i].backward()
        assert layer.offset.weight.grad.abs().sum() > 0
        later = [lay.offset.weight.grad for lay in list(m.refiner)[i:]]
        assert all(g is None or (g == 0).all() for g in later)


def test_input_validation(batch):
    with pytest.raises(ValueError, match="frame"):
        EgoPoseFormer(dataclasses.replace(egoposeformer_config("tiny"), frame="W"))
    with pytest.raises(ValueError, match="preset"):
        egoposeformer_config("huge")
    m = _model("L")
    bad = dict(batch, images=batch["images"][:, :, :1])
    with pytest.raises(ValueError, match="images"):
        m(bad)
    with pytest.raises(KeyError, match="T_middle_cam"):
        m({k: v for k, v in batch.items() if k != "T_middle_cam"})


def test_loss_decreases_on_a_tiny_batch(batch):
    torch.manual_seed(0)
    m = EgoPoseFormer(egoposeformer_config("tiny", frame="F")).double().train()
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, _ = m.loss(batch, m(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert all(math.isfinite(x) for x in losses)
    assert losses[-1] < 0.3 * losses[0]


def test_paper_size_parameter_count():
    m = EgoPoseFormer(EgoPoseFormerConfig())
    n = sum(p.numel() for p in m.parameters())
    assert n == 14_465_782
    assert sum(p.numel() for p in m.fpn.parameters()) == 11_447_616
