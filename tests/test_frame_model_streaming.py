"""FRAME end to end and StreamingFRAME: same outputs as the batched STF (warm-up included),
reset, torch.compile without graph breaks, torch.export."""

from __future__ import annotations

import math

import pytest
import torch

from egogeom.io import FrameDataset, collate
from egogeom.io.toy import write_toy_dataset
from egogeom_models.base import normalize_images
from egogeom_models.models import FRAME, FrameBackboneConfig, FRAMEConfig, STFConfig
from egogeom_models.models.frame_model.streaming import StreamingFRAME
from egogeom_models.nn import TrunkConfig
from egogeom_models.registry import build_model, config_from_dict, config_to_dict

N = 7  # frames of the stream
W = 4  # STF window


def tiny(padding: str = "repeat") -> FRAMEConfig:
    return FRAMEConfig(
        FrameBackboneConfig(
            trunk=TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)), head_hidden=16
        ),
        STFConfig(window=W, dim=32, ff=32, heads=4, layers=2, dropout=0.0, padding=padding),
    )


@pytest.fixture(scope="module")
def stream(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("toy")
    write_toy_dataset(root, sequences=("actor00_seq1",), actions=("walk",), n_frames=N)
    ds = FrameDataset(root, images=True, image_size=(32, 32), window=N)
    return collate([ds[0]])


def make(padding: str) -> FRAME:
    torch.manual_seed(0)
    m = build_model(tiny(padding)).eval()
    torch.nn.init.normal_(m.stf.readout.weight, std=0.1)  # a non-trivial STF
    return m


def batched_reference(m: FRAME, b: dict) -> torch.Tensor:
    """(N, 1, J, 3): the batched STF on the window ending at every step, padded the same way."""
    with torch.no_grad():
        pts = torch.stack(
            [
                m.backbone.keypoints(normalize_images(b["images"][:, i]), b["cameras"])[0].points
                for i in range(N)
            ],
            1,
        )
        outs = []
        for n in range(N):
            lo = max(0, n - W + 1)
            win = {
                **b,
                "initial_views": pts[:, lo : n + 1],
                "T_world_middle_tracked": b["T_world_middle_tracked"][:, lo : n + 1],
            }
            outs.append(m.stf.predict_camera(win, m.stf(win)))
    return torch.stack(outs)


@pytest.mark.parametrize("padding", ["repeat", "mask"])
def test_streaming_matches_batched_stf_with_warmup_and_reset(stream, padding):
    m = make(padding)
    ref = batched_reference(m, stream)
    s = m.streaming(stream["cameras"][0], stream["T_middle_cam"][0]).eval()
    for _ in range(2):  # the second pass after reset() replays the warm-up exactly
        with torch.no_grad():
            got = torch.stack(
                [
                    s(stream["images"][:, n], stream["T_world_middle_tracked"][:, n])
                    for n in range(N)
                ]
            )
        torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)
        assert int(s.count) == N
        s.reset()
    # the full window of the batched FRAME model gives its last streaming step
    full = {
        **stream,
        "images": stream["images"][:, -W:],
        "T_world_middle_tracked": stream["T_world_middle_tracked"][:, -W:],
    }
    with torch.no_grad():
        torch.testing.assert_close(m.predict(full), ref[-1], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(m.predict(stream), ref[-1], atol=1e-5, rtol=1e-5)


def test_padding_modes_differ_during_warmup_only(stream):
    ma, mb = make("repeat"), make("mask")  # the same seed: the same weights
    for pa, pb in zip(ma.parameters(), mb.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, atol=0, rtol=0)
    a, b = batched_reference(ma, stream), batched_reference(mb, stream)
    assert (a[1] - b[1]).abs().max() > 1e-6  # two real steps + two padded: the modes differ
    torch.testing.assert_close(a[W - 1 :], b[W - 1 :])  # full windows: nothing is padded


def test_compiles_without_graph_breaks_and_exports(stream):
    m = make("mask")
    s = m.streaming(stream["cameras"][0], stream["T_middle_cam"][0]).eval()
    x, pose = stream["images"][:, 0], stream["T_world_middle_tracked"][:, 0]
    with torch.no_grad():
        eager = [
            s(stream["images"][:, n], stream["T_world_middle_tracked"][:, n]) for n in range(2)
        ]
        s.reset()
        compiled = torch.compile(s, backend="eager", fullgraph=True)  # fails on any graph break
        got = [
            compiled(stream["images"][:, n], stream["T_world_middle_tracked"][:, n])
            for n in range(2)
        ]
    for a, b in zip(eager, got, strict=True):
        torch.testing.assert_close(a, b)
    s.reset()
    ep = torch.export.export(s, (x, pose))
    step = ep.module()
    with torch.no_grad():
        outs = [
            step(stream["images"][:, n], stream["T_world_middle_tracked"][:, n]) for n in range(2)
        ]
    for a, b in zip(eager, outs, strict=True):  # buffer mutation (the ring buffer) is exported
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_frame_model_loss_decreases_and_round_trip(stream):
    torch.manual_seed(0)
    m = FRAME(tiny())
    b = {**stream, "images": stream["images"][:, -W:]}
    b.update(
        {k: stream[k][:, -W:] for k in ("T_world_middle_tracked", "joints_cam", "joints_world")}
    )
    opt = torch.optim.AdamW(m.parameters(), 3e-3)
    losses = []
    for _ in range(12):
        out = m(b)
        assert out["joints_cam"].shape == (1, W, 2, 15, 3)
        assert out["joints_floor"].shape == (1, W, 15, 3)
        loss, parts = m.loss(b, out)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["loss"])
    assert all(math.isfinite(v) for v in losses) and losses[-1] < 0.5 * losses[0], losses
    assert config_from_dict(config_to_dict(m.config)) == m.config
    assert m.predict_camera(b, out).shape == (1, 15, 3)


def test_streaming_errors(stream):
    m = make("repeat")
    cams, rig = stream["cameras"][0], stream["T_middle_cam"][0]
    with pytest.raises(ValueError, match="cameras"):
        StreamingFRAME(m.backbone, m.stf, cams[0], rig)
    with pytest.raises(ValueError, match="T_device_cams"):
        StreamingFRAME(m.backbone, m.stf, cams, rig[:1])
    with pytest.raises(ValueError, match="batch_size"):
        StreamingFRAME(m.backbone, m.stf, cams, rig, batch_size=0)
    with pytest.raises(ValueError, match="agree"):
        FRAME(FRAMEConfig(stf=STFConfig(num_joints=14)))
    s = StreamingFRAME(m.backbone, m.stf, cams, rig).double()
    assert s.cameras.dtype == torch.float64 and s.preds.dtype == torch.float64
