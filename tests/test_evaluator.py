"""Evaluator: order/window independence, de-duplication, track boundaries, outputs."""

import csv
import json
import math

import numpy as np
import pytest
import torch

from egogeom import metrics as M
from egogeom.metrics import Evaluator
from egogeom.skeleton import MO2CAP2


def dataset(seed=0):
    """Three tracks (two sequences share an action) with a frame gap in one."""
    g = torch.Generator().manual_seed(seed)
    tracks = {}
    for seq, act, n in [
        ("actor01_seq1", "walk", 40),
        ("actor01_seq1", "jump", 25),
        ("actor02_seq1", "walk", 30),
    ]:
        t = torch.arange(n, dtype=torch.float64)
        gt = torch.randn(1, 15, 3, generator=g, dtype=torch.float64) * 0.3 + torch.tensor(
            [0.0, 0.8, 0.0]
        )
        gt = (
            gt
            + 0.01 * t[:, None, None] * torch.tensor([1.0, 0.0, 0.0])
            + 0.02 * torch.randn(n, 15, 3, generator=g, dtype=torch.float64)
        )
        gt[:, list(MO2CAP2.feet), 1] = 0.02 + 0.01 * torch.rand(
            n, 4, generator=g, dtype=torch.float64
        )
        pred = gt + 0.04 * torch.randn(n, 15, 3, generator=g, dtype=torch.float64)
        idx = np.arange(n)
        if act == "jump":
            idx = np.concatenate([np.arange(10), np.arange(15, 30)])  # gap 10..14
        tracks[(seq, act)] = (idx, pred, gt)
    return tracks


def close(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            close(a[k], b[k])
    elif a is None or b is None:
        assert a is None and b is None
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (a, b)
    else:
        assert a == b


def at_once(tracks, **kw):
    ev = Evaluator(**kw)
    for (seq, act), (idx, p, g) in tracks.items():
        ev.update(p, g, sequence=seq, action=act, frame_index=idx)
    return ev.compute()


def test_windows_shuffled_and_at_once_agree():
    tracks = dataset()
    ref = at_once(tracks)
    # overlapping windows of 8 with stride 5, presented in random order, batched in 3s
    windows = []
    for (seq, act), (idx, p, g) in tracks.items():
        for a in range(0, len(idx) - 7, 5):
            windows.append((seq, act, idx[a : a + 8], p[a : a + 8], g[a : a + 8]))
        windows.append((seq, act, idx[-8:], p[-8:], g[-8:]))
    rng = np.random.default_rng(0)
    rng.shuffle(windows)
    ev = Evaluator()
    for k in range(0, len(windows), 3):
        chunk = windows[k : k + 3]
        ev.update(
            torch.stack([w[3] for w in chunk]),
            torch.stack([w[4] for w in chunk]),
            sequence=[w[0] for w in chunk],
            action=[w[1] for w in chunk],
            frame_index=np.stack([w[2] for w in chunk]),
        )
    res = ev.compute()
    close(res.to_dict(), ref.to_dict())
    # single frames, shuffled
    ev = Evaluator()
    frames = [
        (s, a, int(i), p[k], g[k])
        for (s, a), (idx, p, g) in tracks.items()
        for k, i in enumerate(idx)
    ]
    rng.shuffle(frames)
    for s, a, i, p, g in frames:
        ev.update(p[None, None], g[None, None], sequence=s, action=a, frame_index=i)
    close(ev.compute().to_dict(), ref.to_dict())
    assert len(ev) == res.num_frames == 40 + 25 + 30


def test_global_values_match_the_functions():
    tracks = dataset(1)
    res = at_once(tracks)
    p = torch.cat([t[1] for t in tracks.values()])
    g = torch.cat([t[2] for t in tracks.values()])
    assert res["MPJPE"] == pytest.approx(M.mpjpe(p, g).item())
    assert res["PA-MPJPE"] == pytest.approx(M.pa_mpjpe(p, g).item())
    assert res["3D-PCK"] == pytest.approx(M.pck(p, g).item())
    assert res["PCK-AUC"] == pytest.approx(M.pck_auc(p, g).item())
    assert res["NPP"] == pytest.approx(M.npp(p).item())
    assert res["MPE"] == pytest.approx(M.mpe(p).item())
    # temporal metrics: per contiguous segment, pooled over samples (never across the gap)
    segs = []
    for idx, pp, gg in tracks.values():
        cut = np.flatnonzero(np.diff(idx) != 1) + 1
        for part_p, part_g in zip(  # noqa: B905
            np.split(np.arange(len(idx)), cut), np.split(np.arange(len(idx)), cut)
        ):
            segs.append((pp[part_p], gg[part_g]))
    jit = torch.cat([M.jitter(s[0], reduction="none").flatten() for s in segs]).mean()
    assert res["Jitter"] == pytest.approx(jit.item())
    jit_gt = torch.cat([M.jitter(s[1], reduction="none").flatten() for s in segs]).mean()
    assert res.gt_reference["Jitter"] == pytest.approx(jit_gt.item())
    fs = [M.foot_sliding(s[0], 30.0, reduction="none") for s in segs]
    cs = [M.foot_contact(s[0]) for s in segs]
    expected = sum(f.sum() for f in fs) / sum(c.sum() for c in cs)
    assert res["FS"] == pytest.approx(expected.item())
    # crossing the gap would change jitter: the evaluator must not do it
    idx, pp, _ = tracks[("actor01_seq1", "jump")]
    assert M.jitter(pp).item() != pytest.approx(
        torch.cat(
            [
                M.jitter(pp[:10], reduction="none").flatten(),
                M.jitter(pp[10:], reduction="none").flatten(),
            ]
        )
        .mean()
        .item()
    )


def test_per_scope_breakdowns():
    tracks = dataset(2)
    res = at_once(tracks)
    assert set(res.per_sequence) == {"actor01_seq1", "actor02_seq1"}
    assert set(res.per_action) == {"walk", "jump"}
    p, g = tracks[("actor01_seq1", "jump")][1:]
    assert res.per_action["jump"]["MPJPE"] == pytest.approx(M.mpjpe(p, g).item())
    walk = [tracks[("actor01_seq1", "walk")], tracks[("actor02_seq1", "walk")]]
    pw = torch.cat([w[1] for w in walk])
    gw = torch.cat([w[2] for w in walk])
    assert res.per_action["walk"]["MPJPE"] == pytest.approx(M.mpjpe(pw, gw).item())
    # per joint, merged and per part
    allp = torch.cat([t[1] for t in tracks.values()])
    allg = torch.cat([t[2] for t in tracks.values()])
    pj = M.mpjpe(allp, allg, reduction="none").mean(0)
    i, k = MO2CAP2.index("LeftLeg"), MO2CAP2.index("RightLeg")
    assert res.per_joint["LeftLeg"]["MPJPE"] == pytest.approx(pj[i].item())
    assert res.per_joint_merged["Leg"]["MPJPE"] == pytest.approx(((pj[i] + pj[k]) / 2).item())
    assert res.per_part["lower"]["MPJPE"] == pytest.approx(pj[list(MO2CAP2.lower)].mean().item())
    assert res.errors.shape == (95, 15)


def test_duplicates_last_or_first_wins():
    p = torch.zeros(1, 3, 15, 3)
    g = torch.zeros(1, 3, 15, 3)
    for keep, expected in (("last", 200.0), ("first", 100.0)):
        ev = Evaluator(keep=keep)
        ev.update(p + torch.tensor([0.1, 0, 0]), g, sequence="s", action="a", frame_index=0)
        ev.update(
            p + torch.tensor([0.2, 0, 0]), g, sequence="s", action="a", frame_index=[[0, 1, 2]]
        )
        res = ev.compute()
        assert res["MPJPE"] == pytest.approx(expected, rel=1e-6)
        assert res.num_frames == 3


def test_short_tracks_report_none_for_temporal_metrics():
    ev = Evaluator()
    x = torch.rand(2, 1, 15, 3)
    ev.update(x, x, sequence=["a", "b"], action="x", frame_index=[0, 5])
    res = ev.compute()
    assert res["Jitter"] is None and res["Jerk"] is None
    assert res["FS"] == 0.0  # no contact steps: 0 by definition
    assert "—" in res.table()


def test_table_json_csv(tmp_path):
    res = at_once(dataset(3))
    table = res.table("Ours")
    lines = table.splitlines()
    assert lines[0].split("|")[2].strip().startswith("MPJPE")
    order = [c.strip().split(" ")[0] for c in lines[0].split("|")[2:-1]]
    assert order == ["MPJPE", "PA-MPJPE", "3D-PCK", "Jitter", "NPP", "MPE", "FS"]
    assert lines[2].startswith("| Ours | ") and lines[3].startswith("| Ground truth | — | — | — |")
    assert f"{res['MPJPE']:.2f}" in lines[2]
    j = res.to_json(tmp_path / "out" / "metrics.json")
    data = json.loads(j.read_text())
    assert data["metrics"]["MPJPE"] == pytest.approx(res["MPJPE"])
    assert data["units"]["FS"] == "cm/s"
    c = res.to_csv(tmp_path / "metrics.csv")
    rows = list(csv.DictReader(c.open()))
    assert rows[0]["scope"] == "global" and float(rows[0]["MPJPE"]) == pytest.approx(res["MPJPE"])
    assert {r["scope"] for r in rows} >= {"sequence", "action", "joint", "joint_merged", "part"}
    assert not list(tmp_path.glob("**/*.tmp"))  # atomic writes leave no temp files
    assert "| Ours |" in M.format_table({"Ours": res, "Other": res})


def test_bad_updates():
    ev = Evaluator()
    x = torch.zeros(2, 4, 15, 3)
    with pytest.raises(ValueError, match="same shape"):
        ev.update(x, x[:, :3], sequence="s", action="a", frame_index=0)
    with pytest.raises(ValueError, match=r"pred: expected shape \(B, T, 15, 3\)"):
        ev.update(x[..., :14, :], x[..., :14, :], sequence="s", action="a", frame_index=0)
    with pytest.raises(ValueError, match="sequence: expected 2 names"):
        ev.update(x, x, sequence=["s"], action="a", frame_index=0)
    with pytest.raises(ValueError, match="frame_index"):
        ev.update(x, x, sequence="s", action="a", frame_index=np.zeros((3, 4), dtype=int))
    with pytest.raises(TypeError, match="frame_index"):
        ev.update(x, x, sequence="s", action="a", frame_index=np.array([0.5, 1.0]))
    y = x.clone()
    y[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="gt: contains NaN"):
        ev.update(x, y, sequence="s", action="a", frame_index=0)
    with pytest.raises(ValueError, match="no frames"):
        ev.compute()
    with pytest.raises(ValueError, match="fps"):
        Evaluator(fps=-1)
