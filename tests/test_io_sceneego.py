"""SceneEgo: pose pickles read without executing them, synchronisation, the camera pose checked;
``egogeom convert --from sceneego`` to one-view FRAME-layout data."""

from __future__ import annotations

import json
import os
import pickle

import numpy as np
import pytest

from egogeom.cli import main
from egogeom.io import DatasetError, FrameDataset, FrameReader, layout, stored_views
from egogeom.io.check import check_dataset
from egogeom.io.convert import convert_sceneego, up_rotation
from egogeom.io.formats import sceneego as se


def test_read_sequence_maps_mocap_ids_to_images_and_checks_the_pose(tmp_path):
    folder = se.write_fixture(tmp_path / "diogo1", n_frames=5, seed=4)
    seq = se.read_sequence(folder)
    assert seq.ext_ids.tolist() == [1000, 1001, 1002, 1003, 1004]  # the None item is skipped
    assert seq.image_ids.tolist() == [400, 401, 402, 403, 404]
    assert seq.image_path(2).name == "img_000402.jpg"
    assert seq.joints_cam.shape == seq.joints_world.shape == (5, 15, 3)
    assert seq.pose_error_m < 1e-12
    T = seq.T_world_cam[3]
    back = (seq.joints_world[3] - T[:3, 3]) @ T[:3, :3]  # R^T (p - t)
    np.testing.assert_allclose(back, seq.joints_cam[3], atol=1e-12)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /dev/null",))


def test_the_unpickler_builds_arrays_and_containers_only(tmp_path):
    ok = tmp_path / "ok.pkl"
    ok.write_bytes(pickle.dumps([{"a": np.arange(3.0), "b": (1, "x")}, None]))
    out = se.safe_load_pickle(ok)
    assert np.array_equal(out[0]["a"], [0.0, 1.0, 2.0]) and out[0]["b"] == (1, "x")
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(pickle.dumps([_Evil()]))
    with pytest.raises(
        DatasetError, match="refused to load posix.system|refused to load os.system"
    ):
        se.safe_load_pickle(bad)
    (tmp_path / "cut.pkl").write_bytes(ok.read_bytes()[:10])
    with pytest.raises(DatasetError, match="unreadable pose pickle"):
        se.safe_load_pickle(tmp_path / "cut.pkl")


def _edit(folder, fn):
    path = folder / se.POSE_FILES[0]
    items = pickle.loads(path.read_bytes())
    fn(items)
    path.write_bytes(pickle.dumps(items))
    return path


@pytest.mark.parametrize(
    "fn, message",
    [
        (lambda it: it[2].pop("ego_pose_gt"), "item 2: missing key 'ego_pose_gt'"),
        (
            lambda it: it[1].__setitem__("ext_pose_gt", np.zeros((14, 3))),
            r"item 1: ext_pose_gt: .*\(15, 3\)",
        ),
        (lambda it: it[1]["ego_camera_matrix"].__setitem__((0, 0), 3.0), "item 1: .*not rigid"),
        (lambda it: it[1].__setitem__("ext_id", "a"), "item 1: ext_id: expected an integer"),
        (lambda it: it[3]["ego_pose_gt"].__setitem__((0, 2), 9.0), "is not the camera's pose"),
        (lambda it: it.__setitem__(slice(None), [None, None]), "no annotated frame"),
    ],
)
def test_bad_items_name_the_file_and_the_item(tmp_path, fn, message):
    folder = se.write_fixture(tmp_path, n_frames=3)
    path = _edit(folder, fn)
    with pytest.raises(DatasetError, match=message) as err:
        se.read_sequence(folder)
    assert err.value.path == path


def test_missing_files_are_named(tmp_path):
    with pytest.raises(DatasetError, match="missing file"):
        se.read_sequence(tmp_path)
    folder = se.write_fixture(tmp_path / "s")
    (folder / "syn.json").write_text('{"ego": 1}')
    with pytest.raises(DatasetError, match="expected {'ego': int, 'ext': int}"):
        se.read_sequence(folder)


# ---------------------------------------------------------------------------------- convert
@pytest.fixture
def source(tmp_path):
    """Three takes of two people in a z-up mocap frame (SceneEgo's names: diogo1, diogo2, ...)."""
    for name, n, seed in (("diogo1", 4, 1), ("diogo2", 3, 2), ("new_jian1", 3, 3)):
        se.write_fixture(tmp_path / "src" / name, n_frames=n, seed=seed, up="z")
    return tmp_path / "src", tmp_path / "src" / "diogo1" / "fisheye.calibration.json"


@pytest.mark.parametrize("up", ["+x", "-x", "+y", "-y", "+z", "-z"])
def test_up_rotation_is_proper_and_takes_up_to_y(up):
    C = up_rotation(up)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(C), 1.0)
    u = np.zeros(3)
    u["xyz".index(up[1])] = 1.0 if up[0] == "+" else -1.0
    np.testing.assert_allclose(C @ u, [0.0, 1.0, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="expected one of"):
        up_rotation("z")


def test_convert_writes_one_view_data_that_check_accepts_and_the_dataset_reads(source, tmp_path):
    import torch

    from egogeom.cameras import OCam
    from egogeom.skeleton import MO2CAP2_EGOWHOLEBODY

    src, cal = source
    out = tmp_path / "out"
    record = convert_sceneego(src, out, cal, progress=False)
    assert sorted(record["actions"]) == [
        "actor00_seq1/diogo1",
        "actor00_seq1/diogo2",
        "actor01_seq1/new_jian1",
    ]  # diogo1 and diogo2 are one person
    assert {a["up"] for a in record["actions"].values()} == {"+z"}
    report = check_dataset(out)  # the stored views (left only) at the tight default tolerances
    assert report.ok, [str(p) for p in report.problems]
    assert stored_views(out, "actor00_seq1") == ("egocam_left",)
    reader = FrameReader(out, views=("left",))
    arrays = reader.action("actor00_seq1", "diogo1")
    data = se.read_sequence(src / "diogo1")
    floor = record["actions"]["actor00_seq1/diogo1"]["floor_height_m"]
    # the joints equal the source's after the axis map (z up -> y up) and the floor shift
    C = up_rotation("+z")
    np.testing.assert_allclose(arrays.joints_3d, data.joints_world @ C.T - [0, floor, 0], atol=1e-6)
    np.testing.assert_allclose(arrays.joints_cam["egocam_left"], data.joints_cam, atol=1e-6)
    toes = arrays.joints_3d[:, [10, 14], 1]
    assert abs(toes.min()) < 1e-3 and (arrays.joints_3d[:, 0, 1] > 1.2).all()  # floor at y = 0
    np.testing.assert_allclose(arrays.poses["egocam_middle"], arrays.poses["egocam_left"])
    meta = reader.meta("actor00_seq1")
    np.testing.assert_array_equal(meta.T_middle_cam["egocam_left"], np.eye(4))
    assert meta.joint_set().names == MO2CAP2_EGOWHOLEBODY.names
    cam = meta.intrinsics["egocam_left"].camera(torch.float64)
    ref = OCam.from_json(cal, dtype=torch.float64)
    pts = torch.tensor([[0.1, -0.2, 1.0], [0.5, 0.3, -0.05]], dtype=torch.float64)  # one past 90
    torch.testing.assert_close(cam.project(pts)[0], ref.project(pts)[0])
    ds = FrameDataset(out, views=("left",), images=True, window=2)
    item = ds[0]
    assert item["images"].shape == (2, 1, 3, 64, 80) and item["joints_world"].shape == (2, 15, 3)
    with pytest.raises(DatasetError, match=r"stores the views \['egocam_left'\] only"):
        FrameDataset(out)[0]  # both views by default: the error says how to read one-view data


def test_convert_resumes_splits_at_gaps_and_the_cli_reports(source, tmp_path, capsys):
    src, cal = source
    path = src / "diogo1" / se.POSE_FILES[0]
    items = pickle.loads(path.read_bytes())
    items[3] = None  # mocap id 1002 not annotated: two runs, 1000-1001 and 1003
    path.write_bytes(pickle.dumps(items))
    out = tmp_path / "out"
    argv = ["convert", "--from", "sceneego", str(src), "--calibration", str(cal), "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    assert "4 actions, 9 frames from sceneego; up +z" in capsys.readouterr().out
    record = json.loads((out / "convert.json").read_text())
    assert record["actions"]["actor00_seq1/diogo1-1"]["source_frames"] == [1000, 1001]
    assert record["actions"]["actor00_seq1/diogo1-2"]["images"] == ["img_000403.jpg"] * 2
    stamp = (layout.action_dir(out, "actor00_seq1", "diogo1-2") / "n_frames.txt").stat()
    assert main([*argv, "--no-progress", "--up", "+z"]) == 0  # complete actions are kept
    after = (layout.action_dir(out, "actor00_seq1", "diogo1-2") / "n_frames.txt").stat()
    assert after.st_mtime_ns == stamp.st_mtime_ns
    assert check_dataset(out).ok


def test_convert_refuses_an_unknown_up_and_names_missing_images(source, tmp_path):
    src, cal = source
    path = src / "diogo2" / se.POSE_FILES[0]
    items = pickle.loads(path.read_bytes())
    c = s = np.sqrt(0.5)
    R = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])  # the mocap frame tilted by 45 deg
    for it in items[1:]:
        it["ext_pose_gt"] = it["ext_pose_gt"] @ R.T
        it["ego_camera_matrix"][:3] = R @ it["ego_camera_matrix"][:3]
    path.write_bytes(pickle.dumps(items))
    with pytest.raises(ValueError, match="more than 30 deg from every axis"):
        convert_sceneego(src / "diogo2", tmp_path / "o1", cal, progress=False)
    record = convert_sceneego(src / "diogo2", tmp_path / "o2", cal, up="+z", progress=False)
    assert record["actions"]["actor00_seq1/diogo2"]["up"] == "+z"  # told, not guessed
    (src / "new_jian1" / "imgs" / "img_000401.jpg").unlink()
    with pytest.raises(DatasetError, match="an annotated frame's image") as err:
        convert_sceneego(src / "new_jian1", tmp_path / "o3", cal, progress=False)
    assert err.value.path.name == "img_000401.jpg"
    assert not layout.action_dir(tmp_path / "o3", "actor00_seq1", "new_jian1").exists()
    with pytest.raises(ValueError, match="no SceneEgo sequence"):
        convert_sceneego(tmp_path / "o2", tmp_path / "o4", cal, progress=False)


def test_a_learner_trains_on_converted_one_view_data_unchanged(source, tmp_path):
    import dataclasses

    from egogeom_models.config.presets.monocular import preset
    from egogeom_models.training import train

    src, cal = source
    out = tmp_path / "out"
    convert_sceneego(src, out, cal, progress=False)
    cfg = preset("tiny")
    assert cfg.data.views == ("left",) and not cfg.data.mirror_right
    cfg = dataclasses.replace(
        cfg,
        data=dataclasses.replace(cfg.data, root=out, test_actors=("actor01",)),
        optim=dataclasses.replace(cfg.optim, batch_size=2, epochs=1),
        out=tmp_path / "run",
        progress=False,
    )
    result = train(cfg, eval_sequences=["actor01_seq1"])
    assert result.global_step >= 1 and result.eval is not None
    assert np.isfinite(result.eval.metrics["MPJPE"])
