"""EgoBody3M: its per-frame JSON read in metres, headset and device axes, its 26 joints by name."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from egogeom.io import DatasetError
from egogeom.io.formats import egobody3m as eb
from egogeom.skeleton import EGOBODY3M26, FRAME69, MO2CAP2, UNREALEGO16, convert

LABELS = (
    "b_head", "b_l_shoulder", "b_l_arm", "b_l_forearm", "b_l_wrist", "b_r_shoulder", "b_r_arm",
    "b_r_forearm", "b_r_wrist", "b_neck0", "b_spine0", "b_spine1", "b_spine2", "b_spine3",
    "b_r_upleg", "b_r_leg", "b_r_foot_twist", "b_r_talocrural", "b_r_subtalar",
    "b_r_transversetarsal", "b_l_upleg", "b_l_leg", "b_l_foot_twist", "b_l_talocrural",
    "b_l_subtalar", "b_l_transversetarsal",
)  # fmt: skip


def test_joint_set_pins_the_dataset_order_and_shares_joints_by_name():
    assert EGOBODY3M26.aliases == LABELS and len(EGOBODY3M26) == eb.N_JOINTS
    shared = [n for n in MO2CAP2.names if n in EGOBODY3M26.names]
    assert len(shared) == 13 and "LeftToeBase" not in shared  # no toes: the foot ends mid-foot
    assert {"Head", "Neck", "Hips"} <= set(FRAME69.names) & set(EGOBODY3M26.names)
    assert "Head" in UNREALEGO16.names
    x = torch.arange(26 * 3, dtype=torch.float64).reshape(26, 3)
    out = convert(x, EGOBODY3M26, MO2CAP2.subset(shared))  # the 13 joints both sets have
    assert torch.equal(out[0], x[EGOBODY3M26.index("Neck")])
    with pytest.raises(ValueError, match="LeftToeBase"):
        convert(x, EGOBODY3M26, MO2CAP2)
    assert EGOBODY3M26.index("b_l_wrist") == EGOBODY3M26.index("LeftHand") == 4  # aliases resolve


def test_read_sequence_in_metres_with_headset_and_device_axes(tmp_path):
    folder = eb.write_fixture(tmp_path / "603778748449547", n_frames=4, seed=2, start=7)
    assert eb.find_sequences(tmp_path) == [folder]
    seq = eb.read_sequence(folder)
    assert seq.frames.tolist() == [7, 8, 9, 10]
    assert seq.joints_world.shape == (4, 26, 3) and seq.joints_2d.shape == (4, 4, 26, 2)
    raw = json.loads((folder / "frame0008.json").read_text())
    np.testing.assert_allclose(seq.joints_world[1], np.array(raw["joint_positions_world_cm"]) / 100)
    T = np.array(raw["world_from_headset_xf_cm"])
    np.testing.assert_allclose(seq.T_world_headset[1, :3, 3], T[:3, 3] / 100)
    np.testing.assert_allclose(seq.T_world_headset[1, :3, :3], T[:3, :3])
    uvz = np.array(raw["projected_joint_positions_cam2_px"])
    np.testing.assert_allclose(seq.joints_2d[1, 2], uvz[:, :2])
    assert np.array_equal(seq.in_front[1, 2], uvz[:, 2] > 0) and not seq.in_front.all()
    # device axes: x right (= -headset x, the wearer's left), y down (= -up), z forward (same)
    D = seq.T_world_device[1, :3, :3]
    np.testing.assert_allclose(D[:, 0], -T[:3, 0])
    np.testing.assert_allclose(D[:, 1], -T[:3, 1])
    np.testing.assert_allclose(D[:, 2], T[:3, 2])
    assert np.linalg.det(D) == pytest.approx(1.0)
    assert seq.image_path(1, 3).name == "frame0008_cam3.jpg"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.pop("joint_positions_world_cm"), "missing key 'joint_positions_world_cm'"),
        (lambda d: d["joint_positions_world_cm"].pop(), r"expected shape \(26, 3\)"),
        (lambda d: d.__setitem__("frame_index", 3), "frame_index: expected 7"),
        (
            lambda d: d["world_from_headset_xf_cm"][0].__setitem__(0, 2.0),
            "world_from_headset_xf_cm: rotations not rigid",
        ),
        (
            lambda d: d["projected_joint_positions_cam1_px"][0].__setitem__(0, float("nan")),
            "projected_joint_positions_cam1_px: contains NaN",
        ),
    ],
)
def test_bad_files_name_the_file_and_the_field(tmp_path, edit, message):
    folder = eb.write_fixture(tmp_path, n_frames=2, start=7)
    path = folder / "frame0007.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(DatasetError, match=message) as err:
        eb.read_sequence(folder)
    assert err.value.path == path


def test_an_empty_folder_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="no frame"):
        eb.read_sequence(tmp_path)
    with pytest.raises(DatasetError, match="not a folder"):
        eb.find_sequences(tmp_path / "missing")


# ---------------------------------------------------------------------------------- convert
@pytest.fixture
def source(tmp_path):
    """Two sequences with images, their four cameras those of ``fixture_cameras``."""
    eb.write_fixture(tmp_path / "src" / "603778748449547", n_frames=4, seed=1, images=True)
    eb.write_fixture(tmp_path / "src" / "112233", n_frames=3, seed=2, images=True)
    return tmp_path / "src"


def test_convert_fits_the_cameras_and_writes_a_frame_layout_check_accepts(source, tmp_path):
    from egogeom.io import FrameDataset, FrameReader
    from egogeom.io.check import check_dataset
    from egogeom.io.convert import convert_egobody3m

    out = tmp_path / "out"
    record = convert_egobody3m(source, out, progress=False)
    assert sorted(record["actions"]) == ["actor00_seq1/112233", "actor01_seq1/603778748449547"]
    assert all(a["pts2d_error_px"] < 1e-9 for a in record["actions"].values())
    report = check_dataset(out)
    assert report.ok, [str(p) for p in report.problems]
    # the fitted cameras and rig are the ones the projections were made with
    cams, T_device_cam = eb.fixture_cameras()
    reader = FrameReader(out)
    meta = reader.meta("actor01_seq1")
    for view, c in (("egocam_left", 0), ("egocam_right", 3)):
        fitted = meta.intrinsics[view].camera(torch.float64)
        for name in ("fx", "fy", "cx", "cy", "k", "p"):
            torch.testing.assert_close(
                getattr(fitted, name), getattr(cams[c], name), atol=1e-8, rtol=0
            )
        np.testing.assert_allclose(meta.T_middle_cam[view], T_device_cam[c], atol=1e-9)
    # world joints in metres; the middle frame is the headset in OpenCV axes
    seq = eb.read_sequence(source / "603778748449547")
    arrays = reader.action("actor01_seq1", "603778748449547")
    np.testing.assert_allclose(arrays.joints_3d, seq.joints_world, atol=1e-5)
    np.testing.assert_allclose(
        arrays.on_device_poses["egocam_middle"], seq.T_world_device, atol=1e-6
    )
    item = FrameDataset(out, joints="all", images=True, window=2)[0]
    assert item["images"].shape == (2, 2, 3, 120, 160) and item["joints_world"].shape == (2, 26, 3)
    with pytest.raises(DatasetError, match="not in the skeleton"):
        FrameDataset(out)[0]  # Mo2Cap2's toes: EgoBody3M's feet end mid-foot


def test_convert_splits_at_gaps_resumes_and_the_cli_reports(source, tmp_path, capsys):
    from egogeom.cli import main
    from egogeom.io import layout

    (source / "112233" / "frame0011.json").unlink()  # frames 10 and 12: two actions
    out = tmp_path / "out"
    argv = ["convert", "--from", "egobody3m", str(source), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "3 actions, 6 frames from egobody3m; cameras fitted to" in printed
    done = layout.action_dir(out, "actor00_seq1", "112233-2") / "n_frames.txt"
    stamp = done.stat().st_mtime_ns
    assert main(argv) == 0 and done.stat().st_mtime_ns == stamp  # complete actions are kept
    assert main(["convert", "--from", "unrealego", str(source), "--out", str(out)]) == 2
    assert "--calibration: required for --from unrealego" in capsys.readouterr().err


def test_convert_refuses_projections_no_lens_fits_and_names_missing_images(source, tmp_path):
    from egogeom.io.convert import convert_egobody3m

    folder = source / "112233"
    rng = np.random.default_rng(0)
    for path in sorted(folder.glob("frame*.json")):
        data = json.loads(path.read_text())
        uvz = np.array(data["projected_joint_positions_cam3_px"])
        uvz[:, :2] += rng.normal(0.0, 2.0, (26, 2))  # 2 px of noise: no central lens
        data["projected_joint_positions_cam3_px"] = uvz.tolist()
        path.write_text(json.dumps(data))
    with pytest.raises(DatasetError, match=r"camera 3: the fitted Fisheye624 lens reprojects"):
        convert_egobody3m(folder, tmp_path / "o1", progress=False)
    record = convert_egobody3m(folder, tmp_path / "o2", cameras=(0, 1), progress=False)
    assert record["sequences"]["actor00_seq1"]["cameras"]["egocam_right"]["source_camera"] == 1
    with pytest.raises(ValueError, match="two different cameras"):
        convert_egobody3m(folder, tmp_path / "o3", cameras=(0, 0), progress=False)
    other = source / "603778748449547"
    (other / "frame0000_cam0.jpg").unlink(missing_ok=True)
    (other / "frame0010_cam0.jpg").unlink()
    with pytest.raises(DatasetError, match="pass image_size") as err:
        convert_egobody3m(other, tmp_path / "o4", progress=False)
    assert err.value.path.name == "frame0010_cam0.jpg"
    (other / "frame0012_cam3.jpg").unlink()
    with pytest.raises(DatasetError, match="missing file"):
        convert_egobody3m(other, tmp_path / "o5", image_size=(160, 120), progress=False)
