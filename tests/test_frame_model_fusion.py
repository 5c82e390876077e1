"""Stereo fusion variants of Tab. "ablations": shapes, frames, invariances, training, rows."""

from __future__ import annotations

import dataclasses
import itertools

import pytest
import torch

from egogeom import frames, se3
from egogeom_models.models import Fusion, FusionConfig
from egogeom_models.models.frame_model.backbone import FrameBackboneConfig
from egogeom_models.models.frame_model.fusion import ABLATION_ROWS
from egogeom_models.registry import build_model, config_from_dict, config_to_dict
from tests.test_frame_model_stf import window_batch, yaw

VALID = [
    dict(views=v, merge=mg, frame=f, condition=c)
    for v, mg, f, c in itertools.product(
        ("left", "stereo"), ("avg", "mlp", "mlp_avg"), ("LR", "L", "M", "F"), (False, True)
    )
    if f != "LR" or (v == "stereo" and mg == "mlp")
]
SMALL = dict(hidden=(32,))


@pytest.mark.parametrize("kw", VALID, ids=lambda kw: "-".join(map(str, kw.values())))
def test_shapes_and_identity_at_init(kw):
    b = window_batch(T=2)
    m = build_model(FusionConfig(**kw, **SMALL)).double()
    out = m(b)
    assert out["joints_frame"].shape == (3, 15, 3) and out["T_frame_L"].shape == (3, 4, 4)
    assert out["views_frame"].shape == (3, 1 if kw["views"] == "left" else 2, 15, 3)
    assert (m.mlp is None) == (kw["merge"] == "avg")
    # untrained: the left view (left / mlp) or the average of the aligned views
    pred = m.predict_camera(b, out)
    left = b["initial_views"][:, -1, 0]
    if kw["views"] == "left" or kw["merge"] == "mlp":
        torch.testing.assert_close(pred, left)
    else:
        T_LR = se3.compose(se3.inverse(b["T_middle_cam"][:, 0]), b["T_middle_cam"][:, 1])
        right_in_L = se3.transform_points(T_LR, b["initial_views"][:, -1, 1])
        torch.testing.assert_close(pred, 0.5 * (left + right_in_L))


def test_frames_of_the_views():
    b = window_batch(T=1)
    T_wm, rig = b["T_world_middle_tracked"][:, -1], b["T_middle_cam"]
    pts = b["initial_views"][:, -1]
    for frame in ("M", "F"):
        out = Fusion(FusionConfig(merge="avg", frame=frame)).double()(b)
        T_world_frame = T_wm if frame == "M" else frames.floor_frame(T_wm)
        for v in range(2):  # independent composition through the world
            T = se3.compose(se3.inverse(T_world_frame), T_wm, rig[:, v])
            torch.testing.assert_close(out["views_frame"][:, v], se3.transform_points(T, pts[:, v]))
    lr = Fusion(FusionConfig(merge="mlp", frame="LR")).double()(b)
    torch.testing.assert_close(lr["views_frame"], pts)  # no alignment at all


@pytest.mark.parametrize("frame", ["LR", "L", "M", "F"])
def test_world_invariance(frame):
    """L/M/LR ignore the world; F (and conditioning) keeps yaw + horizontal shifts only."""
    torch.manual_seed(0)
    merge = "mlp" if frame == "LR" else "mlp_avg"
    m = Fusion(FusionConfig(merge=merge, frame=frame, condition=True, **SMALL)).double()
    torch.nn.init.normal_(m.mlp[-1].weight, std=0.1)
    b = window_batch(T=1)
    A = se3.from_Rt(yaw(0.8), torch.tensor([1.0, 0.0, -2.0], dtype=torch.float64))
    lift = se3.from_Rt(torch.eye(3, dtype=torch.float64), torch.tensor([0, 0.3, 0]).double())
    p = m.predict_camera(b, m(b))
    moved = {**b, "T_world_middle_tracked": A @ b["T_world_middle_tracked"]}
    torch.testing.assert_close(m.predict_camera(moved, m(moved)), p)
    lifted = {**b, "T_world_middle_tracked": lift @ b["T_world_middle_tracked"]}
    assert (m.predict_camera(lifted, m(lifted)) - p).abs().max() > 1e-4  # conditioned: sees it


@pytest.mark.parametrize(
    "kw",
    [
        dict(views="left", merge="mlp", frame="L"),
        dict(merge="mlp", frame="LR"),
        dict(merge="mlp_avg", frame="M"),
        dict(merge="mlp_avg", frame="F"),
        dict(merge="mlp_avg", frame="F", condition=True),
    ],
    ids=str,
)
def test_loss_decreases(kw):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    b = {k: v.float() for k, v in window_batch(B=16, T=1).items()}
    m = Fusion(FusionConfig(**kw, hidden=(64, 64)))
    opt = torch.optim.AdamW(m.parameters(), 3e-3)
    losses = []
    for _ in range(40):
        loss, parts = m.loss(b, m(b))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["loss"])
    assert losses[-1] < 0.7 * losses[0], losses


def test_avg_has_no_parameters_and_its_loss_is_the_average_error():
    b = window_batch(T=1)
    m = Fusion(FusionConfig(merge="avg", frame="M")).double()
    assert sum(p.numel() for p in m.parameters()) == 0
    out = m(b)
    loss, _ = m.loss(b, out)
    err = m.predict_camera(b, out) - b["joints_cam"][:, -1, 0]
    torch.testing.assert_close(loss, err.square().mean())  # a rigid map keeps the L2


def test_left_only_accepts_a_left_cache_and_errors():
    b = window_batch(T=1)
    m = Fusion(FusionConfig(views="left", merge="mlp", frame="F", **SMALL)).double()
    full = m.predict_camera(b, m(b))
    one = {**b, "initial_views": b["initial_views"][:, :, :1]}
    torch.testing.assert_close(m.predict_camera(one, m(one)), full)
    with pytest.raises(ValueError, match="initial_views"):
        Fusion(FusionConfig(**SMALL)).double()(one)
    with pytest.raises(ValueError, match="LR"):
        Fusion(FusionConfig(merge="avg", frame="LR"))
    with pytest.raises(ValueError, match="merge"):
        Fusion(FusionConfig(merge="max"))  # type: ignore[arg-type]
    cfg = FusionConfig(frame="M", condition=True)
    assert config_from_dict(config_to_dict(cfg)) == cfg


def test_ablation_rows_build():
    assert len(ABLATION_ROWS) == 9 and ABLATION_ROWS[-1].fusion is None
    assert [r.paper_mpjpe_mm for r in ABLATION_ROWS] == sorted(
        (r.paper_mpjpe_mm for r in ABLATION_ROWS), reverse=True
    )
    for row in ABLATION_ROWS:
        if row.backbone is not None:
            dataclasses.replace(FrameBackboneConfig(), **row.backbone)
        if row.fusion is not None:
            Fusion(FusionConfig(**row.fusion, **SMALL))
