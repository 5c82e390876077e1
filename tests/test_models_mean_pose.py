"""egogeom_models.models.mean_pose: the exact training mean, its invariances, zero error on a body
that is constant in the tracked F, the training split only, input validation, registry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import frames, se3
from egogeom.frames import T_frame_left
from egogeom.io import FrameDataset, FrameReader, collate, layout
from egogeom.io.toy import toy_action, toy_rig, write_toy_dataset
from egogeom.io.writer import write_action, write_sequence_meta
from egogeom.skeleton import FRAME69
from egogeom_models.data import ResumableSampler, make_loader
from egogeom_models.models import MeanPose, MeanPoseConfig
from egogeom_models.models.mean_pose import joints_in_frame
from egogeom_models.registry import build_model, config_from_dict, config_to_dict
from egogeom_models.training import evaluate

DT = torch.float64
J = 15
TRAIN = ("actor00_seq1", "actor01_seq1")
TEST = ("actor02_seq1",)


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("mean_pose_toy")
    write_toy_dataset(root, sequences=TRAIN + TEST, n_frames=10, image_size=None)
    return root


def _loader(ds, batch_size: int = 7):
    return make_loader(ds, ResumableSampler(len(ds), shuffle=False), batch_size)


def _fit(root: Path, frame: str, **cfg) -> MeanPose:
    ds = FrameDataset(root, sequences=list(TRAIN), cameras=False)
    return MeanPose(MeanPoseConfig(frame=frame, **cfg)).fit(ds)  # type: ignore[arg-type]


# ------------------------------------------------------------------------- the exact mean
def test_L_mean_is_the_mean_of_every_training_frame(toy: Path) -> None:
    """Read independently through the dataset's items (window 1: one item per stored frame)."""
    m = _fit(toy, "L")
    items = FrameDataset(toy, sequences=list(TRAIN), cameras=False, dtype=DT)
    gt = torch.stack([items[i]["joints_cam"][0, 0] for i in range(len(items))])
    assert int(m.num_frames) == len(items) == 2 * 2 * 10
    torch.testing.assert_close(m.mean_frame, gt.mean(0), atol=1e-12, rtol=0)
    assert m.fitted_on == tuple((s, a) for s in TRAIN for a in ("jump", "walk"))
    # it predicts that constant in L for every test frame, whatever the window
    te = FrameDataset(toy, sequences=list(TEST), window=3, undersample=2, cameras=False)
    for batch in _loader(te):
        pred = m.predict(batch)
        torch.testing.assert_close(pred, gt.mean(0).expand_as(pred), atol=1e-12, rtol=0)


@pytest.mark.parametrize("frame", ["M", "F"])
def test_M_and_F_means_through_the_tracked_frames(toy: Path, frame: str) -> None:
    """mu_X = mean_n T_X_L(n) p_L(n), with T_F_L from floor_frame of the tracked middle pose;
    the prediction maps mu_X back with the tracked transform of the test window's last frame."""
    m = _fit(toy, frame)
    items = FrameDataset(toy, sequences=list(TRAIN), cameras=False, dtype=DT)

    def T_X_L(T_wm, T_ml):
        if frame == "M":
            return T_ml
        return se3.inverse(frames.floor_frame(T_wm)) @ T_wm @ T_ml

    pts = []
    for i in range(len(items)):
        it = items[i]
        T = T_X_L(it["T_world_middle_tracked"][0], it["T_middle_cam"][0])
        pts.append(se3.transform_points(T, it["joints_cam"][0, 0]))
        if i == 0:
            got = joints_in_frame(
                frame,
                it["joints_cam"][0, 0],
                it["T_world_middle_tracked"][0],
                it["T_middle_cam"][0],
            )
            torch.testing.assert_close(got, pts[0])
    mu = torch.stack(pts).mean(0)
    torch.testing.assert_close(m.mean_frame, mu, atol=1e-9, rtol=0)
    te = FrameDataset(toy, sequences=list(TEST), window=2, undersample=3, cameras=False, dtype=DT)
    for batch in _loader(te):
        T = T_X_L(batch["T_world_middle_tracked"][:, -1], batch["T_middle_cam"][:, 0])
        want = se3.transform_points(se3.inverse(T), mu.expand(T.shape[0], J, 3))
        torch.testing.assert_close(m.predict(batch), want, atol=1e-9, rtol=0)


def test_fit_is_deterministic_and_reads_only_the_training_sequences(toy: Path, monkeypatch) -> None:
    read: list[str] = []
    orig = FrameReader.action

    def spy(self, sequence, action):
        read.append(sequence)
        return orig(self, sequence, action)

    monkeypatch.setattr(FrameReader, "action", spy)
    a, b = _fit(toy, "F"), _fit(toy, "F")
    assert read and set(read) == set(TRAIN)
    assert torch.equal(a.mean_frame, b.mean_frame) and int(a.num_frames) == int(b.num_frames)
    # predicting reads the test frames' tracked pose and rig only (no images, no cameras)
    assert a.inputs == {"T_world_middle_tracked", "T_middle_cam"}


def test_fit_accepts_a_wrapper_with_frames(toy: Path) -> None:
    class Wrapped:  # as egogeom_models.data.CachedPredictions
        frames = FrameDataset(toy, sequences=list(TRAIN), cameras=False)

    torch.testing.assert_close(
        MeanPose(MeanPoseConfig("F")).fit(Wrapped()).mean_frame, _fit(toy, "F").mean_frame
    )


# ------------------------------------------------------------- a body constant in the floor frame
def _write_constant_in_F(root: Path, sequences, n_frames: int = 12) -> np.ndarray:
    """Toy poses (tracked = ground truth) and a fixed body ``c_F`` (69, 3) in the floor frame of
    the tracked middle pose: joints_world = T_world_F(n) c_F, every camera quantity consistent."""
    rng = np.random.default_rng(3)
    c_F = np.stack(
        [rng.uniform(-0.4, 0.4, 69), rng.uniform(0.1, 1.6, 69), rng.uniform(-0.4, 0.4, 69)], -1
    )
    for s in sequences:
        rig = toy_rig(rng)
        write_sequence_meta(root, s, rig["cameras"], rig["T_middle_cam"], FRAME69.to_index_tree())
        for a in ("walk", "jump"):
            arr = toy_action(rng, rig, n_frames, 69, np.float64)
            poses = arr["poses"]
            T_wF = frames.floor_frame(torch.from_numpy(poses[layout.MIDDLE])).numpy()
            joints = np.einsum("nij,kj->nki", T_wF[:, :3, :3], c_F) + T_wF[:, None, :3, 3]
            jcc, j2d = {}, {}
            for v in layout.VIEWS:
                T = poses[v]
                pc = np.einsum("nji,nkj->nki", T[:, :3, :3], joints - T[:, None, :3, 3])
                uv, _ = rig["cameras"][v].project(torch.from_numpy(pc))
                jcc[v], j2d[v] = pc, uv.numpy()
            write_action(
                root,
                s,
                a,
                joints_3d=joints,
                joints_2d=j2d,
                joints_cam=jcc,
                masks=arr["masks"],
                poses=poses,
                on_device_poses={k: v.copy() for k, v in poses.items()},
            )
    return c_F


def test_body_constant_in_F_gives_zero_error_for_F_not_for_L(tmp_path: Path) -> None:
    _write_constant_in_F(tmp_path, TRAIN + TEST)
    te = FrameDataset(tmp_path, sequences=list(TEST), window=2, undersample=2, cameras=False)
    mpjpe = {}
    for frame in ("L", "M", "F"):
        m = _fit(tmp_path, frame)
        res = evaluate(m, _loader(te))
        assert res is not None and res.num_frames == len(te) > 0
        mpjpe[frame] = res["MPJPE"]
    assert mpjpe["F"] < 1e-3  # mm: the body does not move in F
    assert mpjpe["L"] > 10.0 and mpjpe["M"] > 10.0  # the head moves and turns: not in L or M


# ------------------------------------------------------------------------------- properties
def _poses(g: torch.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random tracked middle poses (n, 4, 4), one rig (4, 4) and joints in L (n, J, 3)."""
    R = se3.exp_so3(0.8 * torch.randn(n, 3, generator=g, dtype=DT))
    t = torch.randn(n, 3, generator=g, dtype=DT) + torch.tensor([0.0, 1.6, 0.0], dtype=DT)
    T_ml = se3.from_Rt(
        se3.exp_so3(0.3 * torch.randn(3, generator=g, dtype=DT)),
        0.05 * torch.randn(3, generator=g, dtype=DT),
    )
    joints = torch.randn(n, J, 3, generator=g, dtype=DT) * 0.3 + torch.tensor([0.0, 0.0, 0.8])
    return se3.from_Rt(R, t), T_ml, joints


def _batch(T_wm: torch.Tensor, T_ml: torch.Tensor) -> dict[str, torch.Tensor]:
    B = T_wm.shape[0]
    return {"T_world_middle_tracked": T_wm[:, None], "T_middle_cam": T_ml.expand(B, 2, 4, 4)}


def _fit_predict(frame, train, test_poses, **cfg) -> torch.Tensor:
    m = MeanPose(MeanPoseConfig(frame=frame, **cfg)).fit_arrays([train])
    return m.predict(_batch(test_poses, train[2]))


@given(
    seed=st.integers(0, 2**16),
    yaw=st.floats(-math.pi, math.pi),
    tx=st.floats(-5.0, 5.0),
    tz=st.floats(-5.0, 5.0),
    floor_height=st.floats(-2.0, 2.0),
)
def test_predictions_ignore_floor_height_and_floor_preserving_world_motions(
    seed, yaw, tx, tz, floor_height
) -> None:
    """Every T_F_L -> S @ T_F_L for one fixed rigid S leaves the predictions unchanged: a
    floor height (F shifted along up) and a world motion that keeps the floor (S = identity)."""
    g = torch.Generator().manual_seed(seed)
    T_wm, T_ml, joints = _poses(g, 20)
    test = _poses(g, 5)[0]
    ref = _fit_predict("F", (joints, T_wm, T_ml), test)
    shifted = _fit_predict("F", (joints, T_wm, T_ml), test, floor_height=floor_height)
    torch.testing.assert_close(shifted, ref, atol=1e-9, rtol=0)
    G = se3.from_Rt(
        se3.exp_so3(torch.tensor([0.0, yaw, 0.0], dtype=DT)), torch.tensor([tx, 0.0, tz], dtype=DT)
    )
    moved = _fit_predict("F", (joints, G @ T_wm, T_ml), G @ test)
    torch.testing.assert_close(moved, ref, atol=1e-9, rtol=0)


@given(seed=st.integers(0, 2**16), height=st.floats(0.5, 2.5))
def test_F_equals_L_when_F_sits_at_a_fixed_rigid_offset_of_L(seed, height) -> None:
    """Level heads (y_M = up) at one height, any yaw and horizontal position: T_F_L is the same
    rigid transform for every frame, so the mean in F predicts exactly the mean in L."""
    g = torch.Generator().manual_seed(seed)
    _, T_ml, joints = _poses(g, 30)

    def level(n: int) -> torch.Tensor:
        yaw = (torch.rand(n, generator=g, dtype=DT) * 2 - 1) * math.pi
        aa = torch.stack([torch.zeros_like(yaw), yaw, torch.zeros_like(yaw)], -1)
        xz = 3 * torch.randn(n, 2, generator=g, dtype=DT)
        t = torch.stack([xz[:, 0], torch.full_like(yaw, height), xz[:, 1]], -1)
        return se3.from_Rt(se3.exp_so3(aa), t)

    T_wm, test = level(30), level(6)
    T_FL, _ = T_frame_left("F", T_wm, T_ml.expand(30, 4, 4))
    torch.testing.assert_close(T_FL, T_FL[:1].expand_as(T_FL), atol=1e-12, rtol=0)  # fixed
    L = _fit_predict("L", (joints, T_wm, T_ml), test)
    F = _fit_predict("F", (joints, T_wm, T_ml), test)
    M = _fit_predict("M", (joints, T_wm, T_ml), test)
    torch.testing.assert_close(F, L, atol=1e-9, rtol=0)
    torch.testing.assert_close(M, L, atol=1e-9, rtol=0)  # one rig: M is always a fixed offset


@given(
    seed=st.integers(0, 2**16),
    frame=st.sampled_from(["L", "M", "F"]),
    delta=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
)
def test_the_mean_is_the_least_squares_constant_in_its_frame(seed, frame, delta) -> None:
    """Training squared error of mu + d (any d, in X) = that of mu + |d|^2 (the cross term
    vanishes at the mean; rigid maps keep distances, so the error is the same in L and in X)."""
    g = torch.Generator().manual_seed(seed)
    T_wm, T_ml, joints = _poses(g, 25)
    m = MeanPose(MeanPoseConfig(frame=frame)).fit_arrays([(joints, T_wm, T_ml)])
    batch = _batch(T_wm, T_ml)

    def sq_error() -> float:
        return float((m.predict(batch) - joints).square().sum(-1).mean())

    base = sq_error()
    d = torch.tensor(delta, dtype=DT)
    with torch.no_grad():
        m.mean_frame += d
    assert sq_error() == pytest.approx(base + float(d.square().sum()), rel=1e-9, abs=1e-12)


@given(seed=st.integers(0, 2**16), split=st.integers(1, 19))
def test_chunks_give_the_same_mean_as_one_array(seed, split) -> None:
    g = torch.Generator().manual_seed(seed)
    T_wm, T_ml, joints = _poses(g, 20)
    whole = MeanPose(MeanPoseConfig("F")).fit_arrays([(joints, T_wm, T_ml)])
    parts = MeanPose(MeanPoseConfig("F")).fit_arrays(
        [
            (joints[:split], T_wm[:split], T_ml),
            (joints[split:], T_wm[split:], T_ml.expand(20 - split, 4, 4)),
        ]
    )
    torch.testing.assert_close(parts.mean_frame, whole.mean_frame, atol=1e-12, rtol=0)
    assert int(parts.num_frames) == 20


# ------------------------------------------------------------------------------- validation
def test_input_validation(toy: Path) -> None:
    g = torch.Generator().manual_seed(0)
    T_wm, T_ml, joints = _poses(g, 4)
    m = MeanPose(MeanPoseConfig("F"))
    with pytest.raises(ValueError, match="empty"):
        m.fit(FrameDataset(toy, sequences=[], cameras=False))
    with pytest.raises(ValueError, match="empty"):
        m.fit_arrays([])
    with pytest.raises(ValueError, match="empty"):
        m.fit_arrays([(joints[:0], T_wm[:0], T_ml)])
    with pytest.raises(ValueError, match=r"\(N, 15, 3\)"):
        m.fit_arrays([(joints[:, :5], T_wm, T_ml)])
    with pytest.raises(ValueError, match="T_world_middle_tracked"):
        m.fit_arrays([(joints, T_wm[:2], T_ml)])
    with pytest.raises(ValueError, match="T_middle_left"):
        m.fit_arrays([(joints, T_wm, T_ml[None].expand(3, 4, 4))])
    bad = joints.clone()
    bad[1, 2, 0] = math.nan
    with pytest.raises(ValueError, match="non-finite"):
        m.fit_arrays([(bad, T_wm, T_ml)])
    with pytest.raises(ValueError, match="left camera"):
        m.fit(FrameDataset(toy, sequences=list(TRAIN), views=("right",), cameras=False))
    with pytest.raises(ValueError, match=r"\(N, 15, 3\)"):  # all 69 joints, J = 15 configured
        m.fit(FrameDataset(toy, sequences=list(TRAIN), joints="all", cameras=False))
    with pytest.raises(TypeError, match="FrameDataset"):
        m.fit([1, 2, 3])
    assert not m.fitted
    with pytest.raises(RuntimeError, match="not fitted"):
        m(_batch(T_wm, T_ml))
    with pytest.raises(KeyError, match="T_middle_cam"):
        m({"T_world_middle_tracked": T_wm[:, None]})
    with pytest.raises(ValueError, match="frame"):
        MeanPose(MeanPoseConfig(frame="R"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="num_joints"):
        MeanPose(MeanPoseConfig(num_joints=0))
    with pytest.raises(ValueError, match="up"):
        MeanPose(MeanPoseConfig(up="w"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="floor_height"):
        MeanPose(MeanPoseConfig(floor_height=math.inf))


def test_registry_state_dict_and_loss(toy: Path) -> None:
    fitted = _fit(toy, "F")
    cfg = config_from_dict(config_to_dict(fitted.config))
    assert cfg == fitted.config and config_to_dict(cfg)["model"] == "mean_pose"
    fresh = build_model(cfg)
    assert isinstance(fresh, MeanPose) and not fresh.fitted
    fresh.load_state_dict(fitted.state_dict())
    assert fresh.fitted and sum(p.numel() for p in fresh.parameters()) == 0
    batch = collate([FrameDataset(toy, sequences=list(TEST), cameras=False)[i] for i in (0, 5)])
    torch.testing.assert_close(fresh.predict(batch), fitted.predict(batch))
    out = fresh(batch)
    loss, parts = fresh.loss(batch, out)
    ref = (fresh.predict_camera(batch, out) - batch["joints_cam"][:, -1, 0]).square().mean()
    torch.testing.assert_close(loss, ref)
    assert parts["mpjpe_mm"] > 0


def test_from_dataset_takes_J_from_the_joint_selection(toy: Path) -> None:
    ds = FrameDataset(toy, sequences=list(TRAIN), joints="all", cameras=False)
    m = MeanPose.from_dataset(ds, "F", floor_height=0.5)
    assert m.config == MeanPoseConfig("F", 69, "y", 0.5) and m.mean_frame.shape == (69, 3)
    ref = MeanPose(MeanPoseConfig("F", 69, "y", 0.5)).fit(ds)
    assert torch.equal(m.mean_frame, ref.mean_frame)
    with pytest.raises(ValueError, match="empty"):
        MeanPose.from_dataset(FrameDataset(toy, sequences=[], cameras=False))
