"""Drawing a dataset sample (``egogeom show``): views with projected skeletons and a 3D view."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from PIL import Image  # noqa: E402

from egogeom.io import layout, read_action, read_sequence_meta  # noqa: E402
from egogeom.io.toy import write_toy_dataset  # noqa: E402
from egogeom.skeleton import FRAME69, MO2CAP2  # noqa: E402
from egogeom.viz import sample as S  # noqa: E402


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("viz") / "toy"
    write_toy_dataset(
        root, sequences=("actor00_seq1",), actions=("walk",), n_frames=4, image_size=(64, 48)
    )
    return root


def test_world_to_plot_is_a_rotation_with_up_vertical():
    R = S.world_to_plot(np.eye(3)).T  # columns: images of the world axes
    assert np.isclose(np.linalg.det(R), 1.0)  # no mirror image
    np.testing.assert_allclose(S.world_to_plot(np.array([0.0, 1.0, 0.0])), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_body_bones_skip_fingers():
    bones = S.body_bones(FRAME69.names, FRAME69.parents)
    names = {FRAME69.names[c] for c, _ in bones} | {FRAME69.names[p] for _, p in bones}
    assert not any(f in n for n in names for f in ("Thumb", "Index", "Middle", "Ring", "Pinky"))
    assert len(bones) == 68 - 42  # 69 joints, one root, 40 finger and 2 hand-end bones
    assert len(S.body_bones(MO2CAP2.names, MO2CAP2.parents)) == 14


def _markers(ax):
    filled = hollow = 0
    for line in ax.get_lines():
        if line.get_marker() == "o":
            if line.get_markerfacecolor() == "none":
                hollow += 1
            else:
                filled += 1
    return filled, hollow


def test_draw_view_marks_visible_and_occluded_differently():
    names, parents = MO2CAP2.names, MO2CAP2.parents
    uv = np.stack([np.linspace(5, 55, 15), np.linspace(5, 40, 15)], -1)
    visible = np.isin(np.arange(15), [0, 4, 5, 9, 12])  # Neck-RightArm-RightForeArm: solid bones
    in_view = np.ones(15, dtype=bool)
    in_view[1] = False  # behind the camera: not drawn
    uv[2] = [-40.0, 10.0]  # outside the image: not drawn
    fig, ax = plt.subplots()
    S.draw_view(ax, np.zeros((48, 64, 3), np.uint8), uv, visible, names, parents, in_view=in_view)
    filled, hollow = _markers(ax)
    assert filled == int(visible.sum())
    assert hollow == 15 - int(visible.sum()) - 2
    # bones: solid between two visible joints, dashed otherwise
    styles = [
        line.get_linestyle() for line in ax.get_lines() if line.get_marker() in ("None", "", None)
    ]
    assert "-" in styles and "--" in styles
    plt.close(fig)


def test_in_view_drops_placeholders(toy):
    meta = read_sequence_meta(toy, "actor00_seq1")
    a = read_action(toy, "actor00_seq1", "walk")
    cam = meta.intrinsics["egocam_left"].camera(torch.float64)
    pc, uv = a.joints_cam["egocam_left"][0], a.joints_2d["egocam_left"][0].copy()
    base = S._in_view(cam, pc, uv)
    assert base.sum() > 30
    uv[0] = [0.0, 0.0]  # a stored placeholder, not the projection
    assert not S._in_view(cam, pc, uv)[0] and base[0]
    behind = pc.copy()
    behind[3] = [0.0, 0.0, -1.0]
    assert not S._in_view(cam, behind, uv)[3]


def test_draw_sample_writes_the_figure(toy, tmp_path):
    out = tmp_path / "sample.png"
    fig = S.draw_sample(toy, frame=2, out=out, dpi=60)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[0] > 100 and img.shape[1] > 300 and img.std() > 10
    axes = fig.get_axes()
    assert len(axes) == 3 and axes[2].name == "3d"
    a = read_action(toy, "actor00_seq1", "walk")
    # views: every visible body joint inside the image gets a filled marker
    for k, v in enumerate(layout.VIEWS):
        uv, vis = a.joints_2d[v][2], a.masks[v][2].astype(bool)
        body = np.array(
            [
                not any(f in n for f in ("Thumb", "Index", "Middle", "Ring", "Pinky", "Hand_end"))
                for n in FRAME69.names
            ]
        )
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < 63.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < 47.5)
        assert _markers(axes[k])[0] == int((vis & body & inside).sum())
    # 3D: four triads (L, R, M, F) of three coloured axes, labelled
    colours = [line.get_color() for line in axes[2].get_lines()]
    assert sum(c in S._AXIS_COLOUR for c in colours) == 4 * 3
    assert sorted(t.get_text() for t in axes[2].texts) == ["F", "L", "M", "R"]
    plt.close(fig)


def test_draw_sample_errors(toy):
    with pytest.raises(ValueError, match="frame"):
        S.draw_sample(toy, "actor00_seq1", "walk", frame=4)
    from egogeom.io import DatasetError

    with pytest.raises(DatasetError):
        S.draw_sample(toy, "actor00_seq1", "nope", frame=0)


def test_show_cli(toy, tmp_path):
    from egogeom.cli import main

    out = tmp_path / "cli.png"
    assert (
        main(
            [
                "show",
                str(toy),
                "--sequence",
                "actor00_seq1",
                "--action",
                "walk",
                "--frame",
                "1",
                "--out",
                str(out),
                "--dpi",
                "50",
            ]
        )
        == 0
    )
    assert out.stat().st_size > 1000
    assert main(["show", str(toy), "--frame", "99", "--out", str(tmp_path / "bad.png")]) == 2
    assert not (tmp_path / "bad.png").exists()
    plt.close("all")
