"""FRAME-layout I/O: writer -> reader round trips and a hand-made folder of the public layout."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from egogeom.io import (
    FrameDataset,
    FrameReader,
    check_dataset,
    layout,
    read_action,
    read_sequence_meta,
)
from egogeom.io.files import decode_jpeg
from egogeom.io.toy import write_toy_dataset
from egogeom.skeleton import FRAME69, MO2CAP2


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    written = write_toy_dataset(root, n_frames=10, image_size=(64, 48), seed=1)
    return root, written


@pytest.fixture(scope="module")
def toy_noimg(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy_noimg")
    written = write_toy_dataset(
        root,
        sequences=("actor02_seq1",),
        actions=("run",),
        n_frames=7,
        image_size=None,
        seed=2,
        dtype=np.float64,
    )
    return root, written


def _assert_action_equal(a, w):
    np.testing.assert_array_equal(a.joints_3d, w["joints_3d"])
    assert a.joints_3d.dtype == w["joints_3d"].dtype
    for v in layout.VIEWS:
        np.testing.assert_array_equal(a.joints_2d[v], w["joints_2d"][v])
        np.testing.assert_array_equal(a.joints_cam[v], w["joints_cam"][v])
        np.testing.assert_array_equal(a.masks[v], w["masks"][v])
    for cam in (*layout.VIEWS, layout.MIDDLE):
        np.testing.assert_array_equal(a.poses[cam], w["poses"][cam])
        np.testing.assert_array_equal(a.on_device_poses[cam], w["on_device_poses"][cam])


@pytest.mark.parametrize("which", ["toy", "toy_noimg"])
def test_writer_reader_round_trip_is_exact(which, request):
    root, written = request.getfixturevalue(which)
    reader = FrameReader(root)
    assert reader.sequences() == sorted({s for s, _ in written})
    for (s, a), w in written.items():
        _assert_action_equal(reader.action(s, a), w)
        meta = reader.meta(s)
        for v in layout.VIEWS:
            np.testing.assert_array_equal(meta.T_middle_cam[v], w["rig"]["T_middle_cam"][v])
            cam = w["rig"]["cameras"][v]
            np.testing.assert_array_equal(meta.intrinsics[v].K, cam.K.numpy())
            np.testing.assert_array_equal(meta.intrinsics[v].d, cam.d.numpy())
            assert (meta.intrinsics[v].width, meta.intrinsics[v].height) == (cam.width, cam.height)
            assert not meta.intrinsics[v].normalized_in_file
        assert meta.joint_names == FRAME69.names


def test_round_trip_images_decode_to_what_was_written(toy):
    root, written = toy
    (s, a), w = next(iter(written.items()))
    reader = FrameReader(root)
    imgs = reader.images(s, a, [0, 3], decoder="pil")
    assert imgs.shape == (2, 2, 48, 64, 3) and imgs.dtype == np.uint8
    for k, f in enumerate([0, 3]):
        for j, v in enumerate(layout.VIEWS):
            path = layout.frame_path(layout.action_dir(root, s, a), v, f)
            with Image.open(path) as im:
                np.testing.assert_array_equal(imgs[k, j], np.asarray(im.convert("RGB")))
            # JPEG at quality 95 of a smooth image stays within a few grey levels
            err = np.abs(imgs[k, j].astype(int) - w["images"][f][j].astype(int))
            assert err.mean() < 2.0
    # the torchvision decoder reads the same files (libjpeg variants may differ by a grey level)
    tv = reader.images(s, a, [0, 3], decoder="torchvision")
    assert np.abs(tv.astype(int) - imgs.astype(int)).max() <= 2


def test_dataset_items_match_written_arrays(toy):
    root, written = toy
    ds = FrameDataset(
        root, window=4, undersample=2, stride=3, joints="all", images=True, decoder="pil"
    )
    idx = MO2CAP2.names
    for i in range(len(ds)):
        item = ds[i]
        w = written[(item["sequence"], item["action"])]
        f = item["frames"].numpy()
        np.testing.assert_array_equal(item["joints_world"].numpy(), w["joints_3d"][f])
        for j, v in enumerate(layout.VIEWS):
            np.testing.assert_array_equal(item["joints_cam"][:, j].numpy(), w["joints_cam"][v][f])
            np.testing.assert_array_equal(
                item["joints_2d"][:, j].numpy(), w["joints_2d"][v][f].astype(np.float32)
            )
            np.testing.assert_array_equal(item["masks"][:, j].numpy(), w["masks"][v][f])
            np.testing.assert_array_equal(item["T_world_cam"][:, j].numpy(), w["poses"][v][f])
            np.testing.assert_array_equal(
                item["T_world_cam_tracked"][:, j].numpy(), w["on_device_poses"][v][f]
            )
        np.testing.assert_array_equal(item["T_world_middle"].numpy(), w["poses"][layout.MIDDLE][f])
        np.testing.assert_array_equal(
            item["T_world_middle_tracked"].numpy(), w["on_device_poses"][layout.MIDDLE][f]
        )
        assert item["images"].shape == (4, 2, 3, 48, 64)
    # the 15 evaluation joints are picked by name from the stored 69
    ds15 = FrameDataset(root, window=2, joints="mo2cap2")
    item = ds15[0]
    w = written[(item["sequence"], item["action"])]
    sel = [FRAME69.index(n) for n in idx]
    np.testing.assert_array_equal(
        item["joints_world"].numpy(), w["joints_3d"][item["frames"].numpy()][:, sel]
    )


def test_conventions_hold_on_items(toy):
    """joints_cam = inv(T_world_cam) joints_world; joints_2d = projection where visible; rig."""
    root, _ = toy
    ds = FrameDataset(root, window=3, joints="mo2cap2", dtype=torch.float64)
    item = ds[len(ds) - 1]
    T = item["T_world_cam"]  # (T, V, 4, 4)
    R, t = T[..., :3, :3], T[..., :3, 3]
    pc = torch.einsum("tvji,tvkj->tvki", R, item["joints_world"][:, None] - t[:, :, None])
    torch.testing.assert_close(pc, item["joints_cam"], atol=1e-6, rtol=0)
    uv, valid = item["cameras"].unsqueeze(0).project(item["joints_cam"].reshape(3, 2, -1, 3))
    m = item["masks"]
    assert (valid | ~m).all()
    assert (uv - item["joints_2d"]).norm(dim=-1)[m].max() < 1e-3
    mid_from_left = item["T_world_middle"] @ item["T_middle_cam"][0]
    torch.testing.assert_close(mid_from_left, T[:, 0], atol=1e-6, rtol=0)


def test_image_size_resizes_images_cameras_and_joints_together(toy):
    root, _ = toy
    ds = FrameDataset(
        root, window=2, images=True, image_size=(32, 24), dtype=torch.float64, decoder="pil"
    )
    item = ds[0]
    assert item["images"].shape == (2, 2, 3, 24, 32)
    cams = item["cameras"]
    assert (cams.width, cams.height) == (32, 24)
    uv, _ = cams.unsqueeze(0).project(item["joints_cam"])
    m = item["masks"]
    assert (uv - item["joints_2d"]).norm(dim=-1)[m].max() < 1e-3


def _kb_project(p, K, d):
    """Independent numpy Kannala-Brandt projection (atan2 form)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    r = np.hypot(x, y)
    th = np.arctan2(r, z)
    dth = th * (1 + d[0] * th**2 + d[1] * th**4 + d[2] * th**6 + d[3] * th**8)
    s = np.where(r > 0, dth / np.where(r > 0, r, 1), 0)
    return np.stack([K[0, 0] * s * x + K[0, 2], K[1, 1] * s * y + K[1, 2]], -1)


def _rotation(a):
    a = np.asarray(a, dtype=float)
    th = np.linalg.norm(a)
    k = a / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * Kx @ Kx


@pytest.fixture(scope="module")
def handmade(tmp_path_factory):
    """The public layout built with numpy/json/PIL only: normalized K, index-form tree, 2 frames."""
    root = tmp_path_factory.mktemp("handmade")
    seq, act, n, J, W, H = "actor07_seq2", "stand", 2, 69, 40, 30
    rng = np.random.default_rng(7)
    meta = root / seq / "meta"
    (meta / "intrinsics").mkdir(parents=True)
    (meta / "skeleton").mkdir()
    (meta / "transforms").mkdir()
    K = np.array([[14.0, 0, 19.5], [0, 14.2, 14.5], [0, 0, 1]])
    d = np.array([0.01, -0.003, 0.0005, 0.0])
    for v in ("egocam_left", "egocam_right"):
        Kn = K.copy()
        Kn[0] /= W
        Kn[1] /= H
        (meta / "intrinsics" / f"{v}.json").write_text(
            json.dumps({"K": Kn.tolist(), "d": d.tolist()})
        )
    tree = [[None, 0]] + [[i - 1, i] for i in range(1, J)]
    (meta / "skeleton" / "index_tree.json").write_text(json.dumps(tree))
    rig = {}
    for v, side in (("egocam_left", -1), ("egocam_right", 1)):
        R = _rotation([0.1, side * 0.2, 0.0])
        tr = np.array([side * 0.04, 0.0, 0.0])
        np.savez(meta / "transforms" / f"{v}_to_egocam_middle.npz", rotations=R, translations=tr)
        rig[v] = (R, tr)
    a = root / seq / "actions" / act
    for sub in (
        "body_tracking",
        "poses",
        "on_device_poses",
        "videos/egocam_left",
        "videos/egocam_right",
    ):
        (a / sub).mkdir(parents=True)
    (a / "n_frames.txt").write_text(f"{n}\n")
    R_down = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # camera z = world -y (looking down)
    head = np.array([[0.0, 1.6, 0.0], [0.05, 1.61, 0.0]])
    Rm = np.stack([_rotation([0.05, 0.1 * i + 0.01, 0.0]) @ R_down for i in range(n)])
    joints = head[:, None] + np.stack(
        [
            rng.uniform(-0.4, 0.4, (n, J)),
            rng.uniform(-1.5, -0.2, (n, J)),
            rng.uniform(-0.4, 0.4, (n, J)),
        ],
        -1,
    )
    np.savez(a / "body_tracking" / "joints_3D.npz", translations=joints)
    for folder in ("poses", "on_device_poses"):
        np.savez(a / folder / "egocam_middle.npz", rotations=Rm, translations=head)
    for v in ("egocam_left", "egocam_right"):
        Rv, tv = rig[v]
        Rc = Rm @ Rv  # T_world_cam = T_world_middle @ T_middle_cam
        tc = head + np.einsum("nij,j->ni", Rm, tv)
        for folder in ("poses", "on_device_poses"):
            np.savez(a / folder / f"{v}.npz", rotations=Rc, translations=tc)
        pc = np.einsum("nji,nkj->nki", Rc, joints - tc[:, None])
        uv = _kb_project(pc, K, d)
        masks = (rng.random((n, J)) < 0.7) & (pc[..., 2] > 0)
        np.savez(a / "body_tracking" / f"joints_{v}.npz", joints2D=uv, joints3D_cc=pc, masks=masks)
        for i in range(n):
            Image.fromarray(rng.integers(0, 255, (H, W, 3), dtype=np.uint8)).save(
                a / "videos" / v / f"frame_{i:05d}.jpg"
            )
    return root, seq, act, joints, K


def test_reads_handmade_public_layout(handmade):
    root, seq, act, joints, K = handmade
    meta = read_sequence_meta(root, seq)
    for v in layout.VIEWS:
        intr = meta.intrinsics[v]
        assert intr.normalized_in_file and (intr.width, intr.height) == (
            40,
            30,
        )  # size from the JPEG header
        np.testing.assert_allclose(intr.K, K, rtol=1e-12)
    assert meta.joint_names == FRAME69.names  # index-form tree: FRAME's 69 names
    a = read_action(root, seq, act)
    np.testing.assert_array_equal(a.joints_3d, joints)
    ds = FrameDataset(root, window=2, images=True, decoder="pil")
    assert len(ds) == 1
    item = ds[0]
    assert item["joints_world"].shape == (2, 15, 3) and item["images"].shape == (2, 2, 3, 30, 40)
    sel = [FRAME69.index(nm) for nm in MO2CAP2.names]
    np.testing.assert_allclose(item["joints_world"].numpy(), joints[:, sel].astype(np.float32))
    # the stored 2D joints (independent numpy KB) agree with egogeom's projection to 1e-3 px
    report = check_dataset(root)
    assert report.ok, [str(p) for p in report.problems]
    assert report.actions[0].max_px_error < 1e-3 and report.actions[0].n_visible > 0


def test_decode_jpeg_matches_pil(handmade):
    root, seq, act, _, _ = handmade
    p = layout.frame_path(layout.action_dir(root, seq, act), "left", 0)
    with Image.open(p) as im:
        np.testing.assert_array_equal(decode_jpeg(p, "pil"), np.asarray(im.convert("RGB")))


def test_image_cache_gives_same_images_and_stays_bounded(toy):
    root, _ = toy
    plain = FrameDataset(root, window=3, images=True, decoder="pil")
    cached = FrameDataset(root, window=3, images=True, decoder="pil", image_cache_mb=0.05)
    for i in (0, 1, 2, 1, 0, len(plain) - 1):
        torch.testing.assert_close(cached[i]["images"], plain[i]["images"], rtol=0, atol=0)
    r = cached.reader
    assert 0 < r._image_bytes <= r.image_cache_bytes and len(r._images) == r._image_bytes // (
        64 * 48 * 3
    )
