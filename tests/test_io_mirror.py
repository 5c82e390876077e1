"""egogeom.io.mirror_item: the mirrored scene keeps every relation of a dataset item."""

from __future__ import annotations

import pytest
import torch

from egogeom.io import FrameDataset, collate, mirror_item, mirror_pose
from egogeom.io.toy import write_toy_dataset
from egogeom.se3 import inverse, transform_points


@pytest.fixture(scope="module")
def item(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, n_frames=4, image_size=(40, 32))
    ds = FrameDataset(root, window=2, images=True, dtype=torch.float64)
    return ds[1]


def test_mirrored_item_is_consistent(item):
    m = mirror_item(item, "mo2cap2")
    # joints_cam = inv(T_world_cam) joints_world, per frame and view
    T_cam_world = inverse(m["T_world_cam"])  # (T, V, 4, 4)
    pred = transform_points(T_cam_world, m["joints_world"][:, None])
    torch.testing.assert_close(pred, m["joints_cam"], atol=1e-6, rtol=0)
    # the mirrored cameras project joints_cam onto the mirrored joints_2d where visible
    cams = m["cameras"]  # batch (V,)
    for t in range(m["joints_cam"].shape[0]):
        uv, ok = cams.project(m["joints_cam"][t])
        vis = m["masks"][t] & ok
        assert vis.any()
        torch.testing.assert_close(uv[vis], m["joints_2d"][t][vis], atol=1e-3, rtol=0)
    # the GT middle pose still composes with the rig
    torch.testing.assert_close(
        m["T_world_middle"][:, None] @ m["T_middle_cam"], m["T_world_cam"], atol=1e-6, rtol=0
    )
    assert torch.equal(m["images"], item["images"].flip(-1))
    assert (m["sequence"], m["action"]) == (item["sequence"], item["action"])


def test_mirroring_twice_is_the_identity_and_batches_mirror_too(item):
    twice = mirror_item(mirror_item(item, "mo2cap2"), "mo2cap2")
    for k, v in item.items():
        if isinstance(v, torch.Tensor):
            torch.testing.assert_close(twice[k], v, atol=1e-9, rtol=0, msg=k)
    batch = collate([item, item])
    mb = mirror_item(batch, "mo2cap2")
    torch.testing.assert_close(mb["joints_cam"][1], mirror_item(item, "mo2cap2")["joints_cam"])
    R = mirror_pose(item["T_world_cam"])[..., :3, :3]
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=R.dtype))


def test_unknown_keys_are_refused(item):
    with pytest.raises(ValueError, match="no mirror rule for \\['initial_cam'\\]"):
        mirror_item({**item, "initial_cam": item["joints_cam"][:, 0]}, "mo2cap2")
