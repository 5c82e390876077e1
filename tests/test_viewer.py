"""``egogeom view`` (egogeom.viz.viewer) on a tiny toy dataset.

Without a browser: the scene data (per-frame MPJPE, penetration and contact from the metrics'
own definitions, projections through the egogeom cameras), the predictions ``.npz`` layout and
its errors, the viser scene tree built server-side, the CLI's errors, and a trained checkpoint
and a cache read through the ``egogeom_models`` plug-in.

With a real headless Chromium (``-m browser``; skipped where none is installed): the client
connects; each node group (skeletons, frames L/R/M/F, floor, frustums) is drawn in the client's
canvas (hiding it changes the client's render); moving the timeline changes the page's
screenshot; the screenshot is not blank; ``--headless-screenshot`` writes such a PNG.
"""

from __future__ import annotations

import importlib.util
import io
import os
from pathlib import Path

import numpy as np
import pytest

from egogeom.cli import main
from egogeom.io import FrameReader
from egogeom.io.files import DatasetError
from egogeom.io.toy import write_toy_dataset
from egogeom.viz.action_scene import contact_per_frame, load_action_scene, project_track
from egogeom.viz.predictions import (
    PredictionSource,
    load_npz_source,
    open_sources,
    save_npz_source,
)

SEQ, ACT = "actor00_seq1", "walk"
N = 6


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("viewer") / "data"
    write_toy_dataset(root, n_frames=N, image_size=(64, 64))
    return root


def _gt(root: Path) -> tuple[np.ndarray, object]:
    r = FrameReader(root)
    return np.asarray(r.action(SEQ, ACT).joints_3d, np.float64), r.meta(SEQ).joint_set()


def _shifted(root: Path, name: str = "shifted") -> PredictionSource:
    gt, js = _gt(root)
    pred = gt + np.array([0.03, 0.0, 0.04])  # 50 mm off every joint
    pred[0] = np.nan  # like a temporal model's first frame
    return PredictionSource(name, pred, js)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- scene data
def test_scene_errors_highlights_and_projections(data: Path) -> None:
    scene = load_action_scene(data, SEQ, ACT, [_shifted(data)])
    gt, pred = scene.tracks
    assert scene.n_frames == N and set(scene.frames) == {"L", "R", "M", "F"}
    np.testing.assert_allclose(gt.mpjpe, 0.0)
    assert np.isnan(pred.mpjpe[0])
    np.testing.assert_allclose(pred.mpjpe[1:], 50.0, rtol=1e-5)
    # F is M's floor frame: on the floor, y up
    np.testing.assert_allclose(scene.frames["F"][:, 1, 3], 0.0, atol=1e-9)
    np.testing.assert_allclose(scene.frames["F"][:, :3, 1], np.tile([0, 1, 0], (N, 1)), atol=1e-9)
    # penetration: exactly the joints below y = 0
    assert (gt.penetrating == (gt.joints[..., 1] < 0)).all()
    # the GT's stored 2D joints are the projection through the same camera model
    r = FrameReader(data)
    uv = project_track(scene, gt, 2, "egocam_left")
    stored = r.action(SEQ, ACT).joints_2d["egocam_left"][2]
    ok = np.isfinite(uv).all(-1)
    assert ok.sum() > 10
    np.testing.assert_allclose(uv[ok], stored[ok], atol=1e-2)
    assert (pred.predicted == (np.arange(N) > 0)).all()


def test_contact_follows_the_metric_and_breaks_at_gaps() -> None:
    J = 3
    joints = np.full((5, J, 3), 1.0)
    joints[:, 0, 1] = [0.01, 0.02, 0.5, 0.01, 0.01]  # joint 0 low at 0, 1, 3, 4
    joints[3] = np.nan  # no prediction at 3: the pairs (2, 3) and (3, 4) do not exist
    c = contact_per_frame(joints, [0, 1])
    assert c[:, 0].tolist() == [True, True, False, False, False]
    assert not c[:, 1:].any()


def test_projection_drawn_onto_the_view(data: Path) -> None:
    from egogeom.viz.action_scene import draw_projections

    scene = load_action_scene(data, SEQ, ACT, [_shifted(data)])
    img = scene.images(2)[0]
    drawn = draw_projections(scene, img, 2, "egocam_left")
    assert drawn.shape == img.shape and drawn.dtype == np.uint8
    assert (drawn != img).any(-1).mean() > 0.02
    none = draw_projections(scene, img, 2, "egocam_left", shown=[False, False])
    assert (none == img).all()


# ------------------------------------------------------------------------ the .npz layout
def test_npz_round_trip_and_errors(data: Path, tmp_path: Path) -> None:
    gt, js = _gt(data)
    path = save_npz_source(
        tmp_path / "p.npz", gt[2:] + 0.01, frames=np.arange(2, N), name="mine", sequence=SEQ
    )
    s = load_npz_source(path, N, js, SEQ, ACT)  # type: ignore[arg-type]
    assert s.name == "mine" and s.predicted.tolist() == [False, False] + [True] * (N - 2)
    np.testing.assert_allclose(s.joints_world[2:], gt[2:] + 0.01, atol=1e-6)
    with pytest.raises(DatasetError, match="the file is for 'actor00_seq1'"):
        load_npz_source(path, N, js, "actor01_seq1", ACT)  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="frames: expected 0 <= frame < 4"):
        load_npz_source(path, 4, js, SEQ, ACT)  # type: ignore[arg-type]
    bad = save_npz_source(tmp_path / "b.npz", gt[:, :15], jointset="unrealego16")
    with pytest.raises(DatasetError, match="'unrealego16' has 16 joints"):
        load_npz_source(bad, N, js, SEQ, ACT)  # type: ignore[arg-type]
    # a predefined subset: compared with the GT on its own joints
    sub = save_npz_source(tmp_path / "m.npz", gt[:, :15], jointset="mo2cap2")
    (src,) = open_sources([sub], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    assert src.joint_set.name == "mo2cap2"
    scene = load_action_scene(data, SEQ, ACT, [src])
    assert np.isfinite(scene.tracks[1].mpjpe).all()
    with pytest.raises(ValueError, match="is not a predictions .npz and no loader reads it"):
        open_sources([tmp_path], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    with pytest.raises(FileNotFoundError, match="does not exist"):
        open_sources([tmp_path / "nope.npz"], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    two = open_sources([path, path], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    assert [t.name for t in two] == ["mine", "mine_2"]


def test_unknown_names_list_the_available(data: Path) -> None:
    with pytest.raises(ValueError, match=r"available: \['actor00_seq1', 'actor01_seq1'\]"):
        load_action_scene(data, "actor09_seq1", ACT)
    with pytest.raises(ValueError, match=r"'run' not found .* available: \['jump', 'walk'\]"):
        load_action_scene(data, SEQ, "run")


def test_cli_help_and_user_errors(data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["view", "--help"])
    assert e.value.code == 0 and "--headless-screenshot" in capsys.readouterr().out
    pytest.importorskip("viser")
    assert main(["view", str(data), "--sequence", "nope"]) == 2
    assert "available: ['actor00_seq1', 'actor01_seq1']" in capsys.readouterr().err
    assert main(["view", str(data), "--frame", str(N)]) == 2
    assert f"--frame: expected 0 <= frame < {N}" in capsys.readouterr().err
    assert main(["view", str(data), "--run", str(data / "missing.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_core_imports_without_viser(data: Path) -> None:
    """viser is imported only when a viewer starts: the core, the CLI and the viewer modules
    import without it, and ``egogeom view`` then says how to install it."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['viser'] = None\n"
        "import egogeom, egogeom.cli, egogeom.viz.viewer, egogeom.viz.view_cli\n"
        f"rc = egogeom.cli.main(['view', {str(data)!r}])\n"
        "assert rc == 2, rc\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "egogeom view needs viser" in run.stderr


# ------------------------------------------------------------------- the server's scene tree
@pytest.fixture()
def viewer(data: Path):
    pytest.importorskip("viser")
    from egogeom.viz.viewer import start_viewer

    v = start_viewer(load_action_scene(data, SEQ, ACT, [_shifted(data)]), port=0)
    yield v
    v.stop()


def test_scene_tree_and_timeline(viewer) -> None:
    from egogeom.viz.viewer import node_names

    names = node_names(viewer.scene)
    assert set(viewer.nodes) == set(names)
    for must in ("/floor", "/world_axes", "/rig/L", "/rig/R", "/rig/M", "/rig/F"):
        assert must in names
    assert {"/cameras/egocam_left", "/cameras/egocam_right"} <= set(names)
    assert {"/skeletons/ground_truth/bones", "/skeletons/shifted/bones"} <= set(names)
    # every node is live in viser's own scene tree
    live = viewer.server.scene._handle_from_node_name
    assert all(live.get(n) is viewer.nodes[n] for n in names)
    bones = viewer.nodes["/skeletons/ground_truth/bones"]
    before = np.array(bones.points)
    frustum_before = np.array(viewer.nodes["/cameras/egocam_left"].position)
    viewer.set_frame(3)
    assert viewer.frame == 3 and int(viewer.gui["frame"].value) == 3
    assert not np.allclose(before, bones.points)
    assert not np.allclose(frustum_before, viewer.nodes["/cameras/egocam_left"].position)
    np.testing.assert_allclose(viewer.nodes["/rig/M"].position, viewer.scene.frames["M"][3][:3, 3])
    assert "| shifted | 50.0 |" in viewer.gui["mpjpe"].content
    # frame 0 has no prediction: its skeleton hides, the GT stays
    viewer.set_frame(0)
    assert not viewer.nodes["/skeletons/shifted/bones"].visible
    assert viewer.nodes["/skeletons/ground_truth/bones"].visible
    viewer.gui["show:ground truth"].value = False  # the toggle's callback redraws
    assert not viewer.nodes["/skeletons/ground_truth/bones"].visible
    with pytest.raises(ValueError, match="frame: expected 0 <= frame < 6"):
        viewer.set_frame(N)


def test_play_advances_the_timeline(viewer) -> None:
    import time

    viewer.gui["fps"].value = 60.0
    viewer.gui["play"].value = True
    end = time.monotonic() + 5.0
    while viewer.frame < 2 and time.monotonic() < end:
        time.sleep(0.02)
    viewer.gui["play"].value = False
    assert viewer.frame >= 2


# ------------------------------------------------------------------------ egogeom_models
def test_checkpoint_and_cache_through_the_plugin(data: Path, tmp_path: Path) -> None:
    """``--run`` with a run folder and with a cache folder: the core finds egogeom_models'
    loader through the entry point; predictions are those of the evaluation protocol."""
    pytest.importorskip("torchvision")
    import torch

    from egogeom_models.caching import cache_predictions
    from egogeom_models.config import DataConfig, OptimConfig, TrainConfig
    from egogeom_models.models.egoposeformer import egoposeformer_config
    from egogeom_models.training import train
    from egogeom_models.training.evaluate import load_model

    cfg = TrainConfig(
        model=egoposeformer_config("tiny", frame="F"),
        data=DataConfig(root=data, test_actors=("actor01",), views=("left", "right"),
                        image_size=(64, 64)),
        optim=OptimConfig(lr=1e-3, epochs=1, batch_size=2),
        out=tmp_path / "runs" / "F",
        device="cpu",
        max_steps=1,
        progress=False,
        num_threads=1,
    )  # fmt: skip
    train(cfg)
    _, js = _gt(data)
    (src,) = open_sources([tmp_path / "runs" / "F"], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    assert src.name == "F" and src.joint_set.name == "mo2cap2"
    assert src.predicted.all()  # window 1: every frame
    model, _ = load_model(tmp_path / "runs" / "F" / "checkpoints" / "last.pt")
    written = cache_predictions(model, cfg.data, [SEQ], "vw", {"trained_on": []},
                                cache_root=tmp_path / "cache")  # fmt: skip
    assert (SEQ, ACT) in written
    folder = tmp_path / "cache" / "actor00_seq1" / "actions" / "jump" / "cache" / "vw"
    (cached,) = open_sources([folder], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    assert cached.name == "cache vw" and cached.joint_set.name == "mo2cap2"
    # the cache holds the same model's predictions: the same joints in the world
    np.testing.assert_allclose(cached.joints_world, src.joints_world, atol=1e-4)
    stray = tmp_path / "stray"
    stray.mkdir()
    for f in ("predictions.npz", "meta.json"):
        (stray / f).write_bytes((folder / f).read_bytes())
    with pytest.raises(ValueError, match="is not <root>/<sequence>/actions/<action>/cache/<name>"):
        open_sources([stray], data, SEQ, ACT, N, js)  # type: ignore[arg-type]
    scene = load_action_scene(data, SEQ, ACT, [src, cached])
    assert [t.name for t in scene.tracks] == ["ground truth", "F", "cache vw"]
    assert torch.isfinite(torch.from_numpy(scene.tracks[1].mpjpe)).all()


# -------------------------------------------------------------------------- a real browser
def _chromium_or_skip() -> None:
    """Skips without viser, playwright or Chromium; fails instead where CI sets
    EGOGEOM_REQUIRE_BROWSER=1 (.ci/run installs the browser, so a skip there is a bug)."""
    from egogeom.viz.browser import find_chromium

    missing = None
    if importlib.util.find_spec("viser") is None:
        missing = 'viser is not installed (pip install -e ".[view]")'
    elif importlib.util.find_spec("playwright") is None:
        missing = 'playwright is not installed (pip install -e ".[view]")'
    elif find_chromium() is None:
        missing = "no Chromium (apt-get install chromium, or set EGOGEOM_CHROMIUM)"
    if missing and os.environ.get("EGOGEOM_REQUIRE_BROWSER") == "1":
        pytest.fail(f"EGOGEOM_REQUIRE_BROWSER=1 but {missing}")
    if missing:
        pytest.skip(missing)


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB")).astype(np.int16)


def _not_blank(img: np.ndarray) -> None:
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 200 and img.std() > 10.0, "the page looks blank"


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels that differ by more than a little (JPEG noise aside)."""
    return int((np.abs(a.astype(np.int16) - b.astype(np.int16)).max(-1) > 40).sum())


@pytest.mark.browser
def test_in_headless_chromium(viewer) -> None:
    _chromium_or_skip()
    from egogeom.viz.browser import headless_page, settled_screenshot
    from egogeom.viz.viewer import wait_for_client

    viewer.set_frame(1)
    with headless_page(viewer.url, size=(960, 640)) as page:
        page.wait_for_selector("canvas")
        client = wait_for_client(viewer)
        assert len(viewer.server.get_clients()) == 1
        assert page.locator("canvas").count() >= 1
        assert page.get_by_text("Timeline").count() >= 1  # the GUI arrived too

        def render() -> np.ndarray:
            return client.get_render(640, 960, timeout=20.0)

        base = render()
        _not_blank(base)
        groups = {
            "skeletons": ["/skeletons/ground_truth/bones", "/skeletons/ground_truth/joints",
                          "/skeletons/shifted/bones", "/skeletons/shifted/joints"],
            "frames L/R/M/F": [f"/rig/{f}" for f in "LRMF"],
            "floor": ["/floor"],
            "frustums": ["/cameras/egocam_left", "/cameras/egocam_right"],
        }  # fmt: skip
        for group, names in groups.items():
            for n in names:
                viewer.nodes[n].visible = False
            hidden = render()
            for n in names:
                viewer.nodes[n].visible = True
            assert _changed(base, hidden) > 100, f"hiding the {group} changes nothing"
        viewer.set_frame(1)
        shot1 = _png(settled_screenshot(page))
        _not_blank(shot1)
        viewer.set_frame(4)
        shot4 = _png(settled_screenshot(page))
        assert shot1.shape == shot4.shape == (640, 960, 3)
        assert _changed(shot1, shot4) > 1000, "moving the timeline left the page unchanged"


@pytest.mark.browser
def test_headless_screenshot_cli(data: Path, tmp_path: Path) -> None:
    _chromium_or_skip()
    out = tmp_path / "docs" / "view.png"
    assert main(["view", str(data), "--headless-screenshot", str(out), "--frame", "2",
                 "--size", "800x500"]) == 0  # fmt: skip
    img = _png(out.read_bytes())
    assert img.shape == (500, 800, 3)
    _not_blank(img)
    assert not list(out.parent.glob(".view.png.*"))  # written atomically
