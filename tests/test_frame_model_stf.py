"""STF: paper size, shapes, F-frame equivariance of its inputs, padding, targets, training."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import se3
from egogeom_models.models import STF, STFConfig
from egogeom_models.models.frame_model.stf import align_history, pad_window, parameter_count
from egogeom_models.registry import build_model, config_from_dict, config_to_dict

SMALL = dict(window=5, dim=32, ff=32, heads=4, layers=2, dropout=0.0)


def yaw(angle: float, dtype=torch.float64) -> torch.Tensor:
    return se3.exp_so3(torch.tensor([0.0, angle, 0.0], dtype=dtype))


def window_batch(B: int = 3, T: int = 5, J: int = 15, seed: int = 0, dtype=torch.float64):
    """Tracked head poses walking about at 1.6 m, a rig 4 cm either side, noisy predictions."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g, dtype=dtype)  # noqa: E731
    head = se3.exp_so3(0.3 * r(B, T, 3) + torch.tensor([-0.4, 0.0, 0.0], dtype=dtype))
    t = torch.cumsum(0.05 * r(B, T, 3), 1) + torch.tensor([0.0, 1.6, 0.0], dtype=dtype)
    T_wm = se3.from_Rt(head, t)
    rig = se3.from_Rt(
        se3.exp_so3(torch.tensor([[-0.7, 0.1, 0.0], [-0.7, -0.1, 0.0]], dtype=dtype)),
        torch.tensor([[0.04, 0, 0], [-0.04, 0, 0]], dtype=dtype),
    ).expand(B, 2, 4, 4)
    joints_cam = r(B, T, 2, J, 3) * 0.3 + torch.tensor([0.0, 0.0, 0.8], dtype=dtype)
    gt_world = se3.transform_points((T_wm[:, :, None] @ rig[:, None])[:, :, 0], joints_cam[:, :, 0])
    return {
        "initial_views": joints_cam + 0.02 * r(B, T, 2, J, 3),
        "T_world_middle_tracked": T_wm,
        "T_middle_cam": rig,
        "joints_cam": joints_cam,
        "joints_world": gt_world,
    }


def test_paper_configuration_and_parameter_count():
    cfg = STFConfig()
    assert (cfg.layers, cfg.dim, cfg.ff, cfg.heads, cfg.window) == (8, 512, 512, 32, 20)
    m = STF(cfg)
    n = sum(p.numel() for p in m.parameters())
    assert n == parameter_count(cfg) == 12_703_789
    assert len(m.layers) == 8 and m.layers[0].heads == 32
    assert m.layers[0].ff1.weight.shape == (512, 512) and m.embed.weight.shape == (512, 90)
    # the same layer layout as torch's reference encoder layer (parameter for parameter)
    ref = torch.nn.TransformerEncoderLayer(512, 32, 512, batch_first=True)
    assert sum(p.numel() for p in m.layers[0].parameters()) == sum(
        p.numel() for p in ref.parameters()
    )
    sin = STF(STFConfig(pos_encoding="sinusoidal", **SMALL))
    assert sum(p.numel() for p in sin.parameters()) == parameter_count(sin.config)


def test_layer_matches_torch_encoder_layer():
    torch.manual_seed(0)
    ours = STF(STFConfig(**SMALL)).layers[0].eval()
    ref = torch.nn.TransformerEncoderLayer(32, 4, 32, dropout=0.0, batch_first=True).eval()
    with torch.no_grad():
        ref.self_attn.in_proj_weight.copy_(ours.qkv.weight)
        ref.self_attn.in_proj_bias.copy_(ours.qkv.bias)
        ref.self_attn.out_proj.weight.copy_(ours.proj.weight)
        ref.self_attn.out_proj.bias.copy_(ours.proj.bias)
        for a, b in ((ref.linear1, ours.ff1), (ref.linear2, ours.ff2)):
            a.weight.copy_(b.weight)
            a.bias.copy_(b.bias)
        for a, b in ((ref.norm1, ours.norm1), (ref.norm2, ours.norm2)):
            a.weight.copy_(b.weight)
            a.bias.copy_(b.bias)
        x = torch.randn(2, 5, 32)
        torch.testing.assert_close(ours(x), ref(x), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("pos", ["learned", "sinusoidal"])
@pytest.mark.parametrize("padding", ["repeat", "mask"])
def test_shapes_and_untrained_is_stereo_average(pos, padding):
    b = window_batch()
    m = build_model(STFConfig(pos_encoding=pos, padding=padding, **SMALL)).double().eval()
    out = m(b)
    assert out["joints_floor"].shape == (3, 5, 15, 3)
    assert out["inputs_floor"].shape == (3, 5, 2, 15, 3)
    assert out["T_floor_cam"].shape == (3, 5, 2, 4, 4) and out["T_world_floor"].shape == (3, 4, 4)
    # zero read-out: the mean of the two aligned views
    torch.testing.assert_close(out["joints_floor"], out["inputs_floor"].mean(2))
    assert m.predict_camera(b, out).shape == (3, 15, 3)
    # a shorter (warm-up) window still predicts every real step
    short = {k: v[:, -2:] if k != "T_middle_cam" else v for k, v in b.items()}
    assert m(short)["joints_floor"].shape == (3, 2, 15, 3)


def test_inputs_are_in_the_latest_floor_frame():
    b = window_batch()
    m = STF(STFConfig(**SMALL)).double()
    out = m(b)
    # the latest middle frame sits straight above F's origin, heading along F's z
    T_fm = se3.compose(se3.inverse(out["T_world_floor"]), b["T_world_middle_tracked"][:, -1])
    torch.testing.assert_close(T_fm[:, [0, 2], 3], torch.zeros(3, 2, dtype=torch.float64))
    torch.testing.assert_close(T_fm[:, 1, 3], b["T_world_middle_tracked"][:, -1, 1, 3])
    assert (T_fm[:, 0, 0].abs() < 1e-9).all() and (T_fm[:, 2, 0] > 0).all()
    # step s of view v: inv(T_world_F) @ T_world_middle(s) @ T_middle_cam(v)
    s, v = 1, 1
    T = se3.compose(
        se3.inverse(out["T_world_floor"]),
        b["T_world_middle_tracked"][:, s],
        b["T_middle_cam"][:, v],
    )
    torch.testing.assert_close(
        out["inputs_floor"][:, s, v], se3.transform_points(T, b["initial_views"][:, s, v])
    )


@given(
    angle=st.floats(-math.pi, math.pi),
    dx=st.floats(-5, 5),
    dz=st.floats(-5, 5),
    dy=st.floats(-1, 1),
    seed=st.integers(0, 50),
)
def test_alignment_equivariance(angle, dx, dz, dy, seed):
    """A rotation about up + a translation of the world (applied to every device pose) leaves
    the STF's F-frame inputs unchanged when horizontal; a vertical shift moves them by exactly it
    (the floor stays at floor_height)."""
    b = window_batch(B=2, T=4, seed=seed)
    A = se3.from_Rt(yaw(angle), torch.tensor([dx, 0.0, dz], dtype=torch.float64))
    ref = align_history(b["initial_views"], b["T_world_middle_tracked"], b["T_middle_cam"])
    moved = align_history(b["initial_views"], A @ b["T_world_middle_tracked"], b["T_middle_cam"])
    torch.testing.assert_close(moved.points, ref.points, atol=1e-9, rtol=0)
    torch.testing.assert_close(moved.T_world_floor, A @ ref.T_world_floor, atol=1e-9, rtol=0)
    shift = torch.tensor([0.0, dy, 0.0], dtype=torch.float64)
    up = se3.from_Rt(torch.eye(3, dtype=torch.float64), shift)
    lifted = align_history(b["initial_views"], up @ b["T_world_middle_tracked"], b["T_middle_cam"])
    torch.testing.assert_close(lifted.points, ref.points + shift, atol=1e-9, rtol=0)


def test_stf_output_is_world_equivariant():
    torch.manual_seed(0)
    m = STF(STFConfig(**SMALL)).double().eval()
    torch.nn.init.normal_(m.readout.weight, std=0.1)
    b = window_batch()
    A = se3.from_Rt(yaw(1.1), torch.tensor([2.0, 0.0, -3.0], dtype=torch.float64))
    moved = {**b, "T_world_middle_tracked": A @ b["T_world_middle_tracked"]}
    o1, o2 = m(b), m(moved)
    torch.testing.assert_close(o1["joints_floor"], o2["joints_floor"], atol=1e-8, rtol=0)
    torch.testing.assert_close(m.predict_camera(b, o1), m.predict_camera(moved, o2))


def test_pad_window():
    x = torch.arange(3.0)[None, :, None]  # (1, 3, 1)
    p, valid = pad_window(x, 5)
    assert p.flatten().tolist() == [0, 0, 0, 1, 2]
    assert valid.tolist() == [False, False, True, True, True]
    with pytest.raises(ValueError, match="window"):
        pad_window(x, 2)


@pytest.mark.parametrize("padding", ["repeat", "mask"])
def test_warmup_padding_semantics(padding):
    torch.manual_seed(0)
    m = STF(STFConfig(padding=padding, **SMALL)).double().eval()
    torch.nn.init.normal_(m.readout.weight, std=0.1)
    b = window_batch()
    short = {k: v[:, -2:] if k != "T_middle_cam" else v for k, v in b.items()}
    y = m(short)["joints_floor"]
    al = align_history(short["initial_views"], short["T_world_middle_tracked"], b["T_middle_cam"])
    if padding == "repeat":  # == the full window with the oldest step repeated in front
        idx = torch.tensor([0, 0, 0, 0, 1])
        rep = {**short, "initial_views": short["initial_views"][:, idx]}
        rep["T_world_middle_tracked"] = short["T_world_middle_tracked"][:, idx]
        torch.testing.assert_close(m(rep)["joints_floor"][:, -2:], y)
    else:  # whatever fills the padded slots is never seen
        pts = torch.cat([torch.randn(3, 3, 2, 15, 3, dtype=torch.float64), al.points], 1)
        valid = torch.tensor([False, False, False, True, True])
        torch.testing.assert_close(m.encode(pts, valid)[:, -2:], y)


@pytest.mark.parametrize("target", ["tracked", "world"])
def test_targets_and_loss_decreases(target):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    b = {k: v.float() for k, v in window_batch(B=8).items()}
    m = STF(STFConfig(target=target, **SMALL))
    out = m(b)
    # perfect predictions have zero loss: the target is the ground truth mapped like the inputs
    perfect = {**out, "joints_floor": m.targets_floor(b, out)}
    assert m.loss(b, perfect)[0].item() < 1e-9
    opt = torch.optim.AdamW(m.parameters(), 1e-3)
    losses = []
    for _ in range(30):
        loss, parts = m.loss(b, m(b))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["loss"])
    assert losses[-1] < 0.7 * losses[0], losses


def test_errors_and_round_trip():
    cfg = STFConfig(**SMALL)
    assert config_from_dict(config_to_dict(cfg)) == cfg
    m = STF(cfg)
    b = {k: v.float() for k, v in window_batch(T=6).items()}
    with pytest.raises(ValueError, match="window"):
        m(b)
    with pytest.raises(ValueError, match="initial_views"):
        m({**b, "initial_views": b["initial_views"][:, :, :1]})
    with pytest.raises(ValueError, match="heads"):
        STF(STFConfig(window=5, dim=30, heads=4))
    with pytest.raises(ValueError, match="padding"):
        STF(STFConfig(padding="zeros"))  # type: ignore[arg-type]
    with pytest.raises(KeyError, match="initial_views"):
        m({"T_world_middle_tracked": b["T_world_middle_tracked"]})
