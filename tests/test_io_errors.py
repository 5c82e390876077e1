"""Missing or corrupt files give errors that name the file; the writer is atomic and resumable."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from egogeom.io import (
    ActionWriter,
    DatasetError,
    FrameDataset,
    FrameReader,
    check_dataset,
    layout,
    list_actions,
    read_action,
    read_sequence_meta,
    write_action,
    write_frames,
    write_sequence_meta,
)
from egogeom.io.toy import toy_action, toy_images, toy_rig, write_toy_dataset

SEQ, ACT = "actor00_seq1", "walk"


@pytest.fixture
def ds(tmp_path):
    write_toy_dataset(
        tmp_path, sequences=(SEQ,), actions=(ACT, "jump"), n_frames=6, image_size=(32, 24), seed=3
    )
    return tmp_path


def _act(root):
    return layout.action_dir(root, SEQ, ACT)


def _problems(root, **kw):
    return [str(p) for p in check_dataset(root, **kw).problems]


def test_clean_dataset_passes(ds):
    assert _problems(ds) == []


def test_truncated_npz_names_the_file(ds):
    path = layout.joints_view_path(_act(ds), "left")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="joints_egocam_left.npz") as err:
        read_action(ds, SEQ, ACT)
    assert err.value.path == path and "corrupt" in str(err.value)
    probs = _problems(ds)
    assert len(probs) == 1 and str(path) in probs[0]


def test_garbage_npz_and_missing_key(ds):
    p = layout.pose_path(_act(ds), "right")
    p.write_bytes(b"not a zip file at all")
    with pytest.raises(DatasetError, match="poses/egocam_right.npz"):
        read_action(ds, SEQ, ACT)
    np.savez(p, rotations=np.tile(np.eye(3), (6, 1, 1)))
    with pytest.raises(
        DatasetError, match=r"egocam_right.npz: missing key\(s\) \['translations'\]"
    ):
        read_action(ds, SEQ, ACT)


def test_pickled_npz_is_refused(ds):
    p = layout.joints_3d_path(_act(ds))
    np.savez(p, translations=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(DatasetError, match="joints_3D.npz"):
        read_action(ds, SEQ, ACT)


def test_wrong_shape_names_file_and_shapes(ds):
    p = layout.joints_view_path(_act(ds), "right")
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["masks"] = arrays["masks"][:-1]
    np.savez(p, **arrays)
    with pytest.raises(
        DatasetError, match=r"joints_egocam_right.npz: masks: expected shape \(6, 69\)"
    ):
        read_action(ds, SEQ, ACT)
    (_act(ds) / "n_frames.txt").write_text("seven")
    with pytest.raises(DatasetError, match="n_frames.txt"):
        read_action(ds, SEQ, ACT)


def test_non_rigid_rotation_is_reported(ds):
    p = layout.on_device_pose_path(_act(ds), "middle")
    with np.load(p) as z:
        R, t = z["rotations"].copy(), z["translations"]
    R[2] *= 1.1  # frame 2 scaled
    np.savez(p, rotations=R, translations=t)
    probs = _problems(ds)
    assert len(probs) == 1 and str(p) in probs[0] and "not rigid" in probs[0]


def test_inconsistent_2d_joints_are_reported_with_max_error(ds):
    p = layout.joints_view_path(_act(ds), "left")
    with np.load(p) as z:
        arrays = {k: z[k].copy() for k in z.files}
    f, j = np.argwhere(arrays["masks"])[0]
    arrays["joints2D"][f, j] += [0.01, 0.0]
    np.savez(p, **arrays)
    probs = _problems(ds)
    assert len(probs) == 1 and str(p) in probs[0] and "0.01 px" in probs[0]
    assert _problems(ds, px_tol=0.05) == []  # the real-data tolerance option
    report = check_dataset(ds, px_tol=0.05)
    assert max(s.max_px_error for s in report.actions) == pytest.approx(0.01, rel=1e-3)


def test_camera_frame_joints_inconsistent(ds):
    p = layout.joints_view_path(_act(ds), "right")
    with np.load(p) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays["joints3D_cc"][0, 0, 2] += 0.01
    np.savez(p, **arrays)
    probs = _problems(ds)
    assert any(str(p) in q and "joints3D_cc" in q for q in probs)


def test_nan_values_are_reported(ds):
    p = layout.joints_3d_path(_act(ds))
    with np.load(p) as z:
        j = z["translations"].copy()
    j[1, 3, 0] = np.nan
    np.savez(p, translations=j)
    probs = _problems(ds)
    assert len(probs) == 1 and str(p) in probs[0] and "NaN" in probs[0]


def test_missing_jpg(ds):
    p = layout.frame_path(_act(ds), "right", 4)
    p.unlink()
    probs = _problems(ds)
    assert probs == [f"{p}: missing file"]
    assert _problems(ds, images=False) == []
    d = FrameDataset(ds, actions=[ACT], window=6, images=True, decoder="pil")
    assert len(d) == 1
    with pytest.raises(DatasetError, match="frame_00004.jpg: missing file"):
        d[0]


def test_corrupt_jpg_and_wrong_size(ds):
    p = layout.frame_path(_act(ds), "left", 2)
    p.write_bytes(b"\xff\xd8garbage")
    probs = _problems(ds)
    assert len(probs) == 1 and str(p) in probs[0]
    from PIL import Image

    Image.new("RGB", (16, 16)).save(p)
    probs = _problems(ds)
    assert any("differ in size" in q for q in probs) and any(
        "intrinsics are for 32x24" in q for q in probs
    )


def test_missing_meta_files(ds):
    intr = layout.intrinsics_path(ds, SEQ, "right")
    intr.write_text("{not json")
    with pytest.raises(DatasetError, match="egocam_right.json: corrupt"):
        read_sequence_meta(ds, SEQ)
    intr.write_text(json.dumps({"K": [[1, 0, 0], [0, 1, 0]], "d": [0, 0, 0, 0]}))
    with pytest.raises(DatasetError, match=r"egocam_right.json: K: expected shape \(3, 3\)"):
        read_sequence_meta(ds, SEQ)
    intr.unlink()  # the actions still hold right views: not a one-camera recording
    assert _problems(ds) == [f"{intr}: missing file (the actions hold this view)"]
    with pytest.raises(DatasetError, match=r"stores the views \['egocam_left'\] only"):
        read_sequence_meta(ds, SEQ)
    for act in (ACT, "jump"):
        shutil.rmtree(layout.video_dir(layout.action_dir(ds, SEQ, act), "right"))
        layout.joints_view_path(layout.action_dir(ds, SEQ, act), "right").unlink()
    assert _problems(ds) == []  # now it is one: the left view is checked alone
    (problem,) = _problems(ds, views=("left", "right"))  # both asked for: the hint is given
    assert problem.startswith(f"{intr}: missing file (the sequence stores the views")
    tr = layout.transform_path(ds, SEQ, "left")
    tr.unlink()
    with pytest.raises(DatasetError, match="egocam_left_to_egocam_middle.npz: missing file"):
        FrameReader(ds).meta(SEQ)


def test_missing_pose_file_and_action_folder(ds):
    p = layout.on_device_pose_path(_act(ds), "middle")
    p.unlink()
    assert _problems(ds) == [f"{p}: missing file"]
    with pytest.raises(DatasetError, match="no_such_action"):
        read_action(ds, SEQ, "no_such_action")
    with pytest.raises(DatasetError, match="unknown sequence"):
        FrameDataset(ds, sequences=["actor09_seq9"])


def test_image_size_needed_when_nothing_tells_it(ds):
    intr = layout.intrinsics_path(ds, SEQ, "left")
    data = json.loads(intr.read_text())
    del data["width"], data["height"]
    intr.write_text(json.dumps(data))
    assert read_sequence_meta(ds, SEQ).intrinsics["egocam_left"].width == 32  # from the JPEG header
    for a in list_actions(ds, SEQ):
        shutil.rmtree(layout.video_dir(layout.action_dir(ds, SEQ, a), "left"))
    with pytest.raises(DatasetError, match="egocam_left.json: image size unknown"):
        read_sequence_meta(ds, SEQ)
    assert read_sequence_meta(ds, SEQ, image_size=(32, 24)).intrinsics["egocam_left"].height == 24


# ---------------------------------------------------------------------------------- writer
def _arrays(n=5, seed=0):
    rng = np.random.default_rng(seed)
    rig = toy_rig(rng, 32, 24)
    return rng, rig, toy_action(rng, rig, n)


def test_one_view_meta_has_the_camera_as_its_middle_frame(tmp_path):
    rig = toy_rig(np.random.default_rng(0))
    left, right = (rig["cameras"][v] for v in layout.VIEWS)
    tree = [[None, "a"]]
    path = write_sequence_meta(tmp_path, SEQ, [left], [np.eye(4)], tree, views=("left",))
    assert sorted(p.name for p in (path / "intrinsics").iterdir()) == ["egocam_left.json"]
    seq = "actor01_seq1"
    T = rig["T_middle_cam"][layout.VIEWS[0]]
    with pytest.raises(ValueError, match="middle frame is its camera"):
        write_sequence_meta(tmp_path, seq, [left], [T], tree, views=("left",))
    with pytest.raises(ValueError, match="views: expected"):
        write_sequence_meta(tmp_path, seq, [right], [np.eye(4)], tree, views=("right",))
    assert not layout.sequence_dir(tmp_path, "actor01_seq1").exists()


def test_writer_validates_input_and_leaves_nothing(tmp_path):
    rng, rig, arr = _arrays()
    bad = dict(arr)
    bad["poses"] = dict(arr["poses"])
    T = bad["poses"]["egocam_left"].copy()
    T[0, :3, :3] *= 2
    bad["poses"]["egocam_left"] = T
    with pytest.raises(ValueError, match=r"poses\['egocam_left'\]: not a rigid transform"):
        write_action(tmp_path, SEQ, ACT, images=toy_images(rng, 5, 32, 24), **bad)
    bad = dict(arr, masks={"egocam_left": arr["masks"]["egocam_left"]})
    with pytest.raises(ValueError, match=r"masks: missing view\(s\) \['egocam_right'\]"):
        write_action(tmp_path, SEQ, ACT, **bad)
    with pytest.raises(ValueError, match="images: 3 of 5 frames"):
        write_action(tmp_path, SEQ, ACT, images=toy_images(rng, 3, 32, 24), **arr)
    acts = layout.actions_dir(tmp_path, SEQ)
    assert list(acts.iterdir()) == []  # no final folder, no staging left behind


def test_action_appears_only_when_complete_and_resumes(tmp_path):
    rng, rig, arr = _arrays(n=6)
    imgs = toy_images(rng, 6, 32, 24)
    # a generator writes 4 frames, then "crashes"
    assert write_frames(tmp_path, SEQ, ACT, 0, imgs[:4]) == 4
    assert list_actions(tmp_path, SEQ) == []  # staging is invisible to readers
    w = ActionWriter(tmp_path, SEQ, ACT)
    assert w.frames_written() == 4  # resume point
    w.write_frames(w.frames_written(), imgs[4:])
    final = w.finish(**arr)
    assert list_actions(tmp_path, SEQ) == [ACT] and final == layout.action_dir(tmp_path, SEQ, ACT)
    assert not (final.parent / f".{ACT}.partial").exists()
    with pytest.raises(FileExistsError, match=ACT):
        write_action(tmp_path, SEQ, ACT, **arr)
    _, _, arr2 = _arrays(n=3, seed=5)
    write_action(tmp_path, SEQ, ACT, overwrite=True, **arr2)
    assert FrameReader(tmp_path).n_frames(SEQ, ACT) == 3
    assert [p.name for p in layout.actions_dir(tmp_path, SEQ).iterdir()] == [ACT]


def test_killed_writer_leaves_consistent_state_and_resumes(tmp_path):
    """SIGKILL a process writing frames; every staged JPEG is whole, no action is visible, and
    a resumed writer completes it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from egogeom.io.files import decode_jpeg

    script = (
        "import sys, numpy as np\n"
        "from egogeom.io import write_frames\n"
        "img = np.full((24, 32, 3), 128, np.uint8)\n"
        "for i in range(100000):\n"
        "    write_frames(sys.argv[1], 'actor00_seq1', 'walk', i, [(img, img)])\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)])
    staging = layout.actions_dir(tmp_path, SEQ) / f".{ACT}.partial"
    deadline = time.time() + 60
    try:
        while time.time() < deadline and proc.poll() is None:
            if len(list(staging.glob("videos/egocam_right/*.jpg"))) >= 5:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert list_actions(tmp_path, SEQ) == []
    for p in staging.rglob("*.jpg"):  # temp files may remain, but no published JPEG is partial
        decode_jpeg(p, "pil")
    w = ActionWriter(tmp_path, SEQ, ACT)
    n = w.frames_written()
    assert n >= 5
    rng, rig, arr = _arrays(n=n + 2)
    w.write_frames(n, toy_images(rng, 2, 32, 24))
    (staging / "videos" / "egocam_left" / ".frame_00001.jpg.dead.tmp").write_bytes(b"half")
    w.finish(**arr)
    assert list_actions(tmp_path, SEQ) == [ACT]
    assert not list(layout.action_dir(tmp_path, SEQ, ACT).rglob("*.tmp"))  # leftovers cleaned
    a = read_action(tmp_path, SEQ, ACT)
    assert a.n_frames == n + 2


BAD_NAMES = ["../escaped_seq", "..", ".", "", "/abs/path", "a/b", "a\\b", "nul\0byte"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_names_that_would_leave_the_root_are_refused_everywhere(tmp_path, name):
    import numpy as np

    from egogeom.io import write_sequence_meta
    from egogeom.skeleton import FRAME69

    root = tmp_path / "root"
    root.mkdir()
    rng = np.random.default_rng(0)
    rig = toy_rig(rng, 32, 24)
    with pytest.raises(ValueError, match="not a folder name"):
        write_sequence_meta(
            root, name, rig["cameras"], rig["T_middle_cam"], FRAME69.to_index_tree()
        )
    arrays = toy_action(rng, rig, 3, len(FRAME69))
    with pytest.raises(ValueError, match="not a folder name"):
        write_action(root, name, "walk", **arrays)
    with pytest.raises(ValueError, match="not a folder name"):
        write_action(root, "actor00_seq1", name, **arrays)
    reader = FrameReader(root)
    with pytest.raises(ValueError, match="not a folder name"):
        reader.action(name, "walk")
    with pytest.raises(ValueError, match="not a folder name"):
        reader.meta(name)
    with pytest.raises(ValueError, match="not a folder name"):
        reader.action("actor00_seq1", name)
    # nothing was written anywhere: not in the root, not beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["root"]
    assert list(root.rglob("*")) == []


def test_a_non_string_name_is_a_type_error(ds):
    with pytest.raises(TypeError, match="sequence: expected a str"):
        FrameReader(ds).meta(3)  # type: ignore[arg-type]
