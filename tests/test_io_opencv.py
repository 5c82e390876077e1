"""OpenCV FileStorage fisheye calibrations (YAML, JSON) <-> KannalaBrandt, against cv2 itself."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from egogeom.io.formats import load_cameras, read_opencv_fisheye, write_opencv_fisheye

F64 = torch.float64
K = np.array([[190.0, 0.0, 319.5], [0.0, 191.0, 239.0], [0.0, 0.0, 1.0]])
D = np.array([0.02, -0.004, 5e-4, -4e-5])


def _cv_write(path, d_shape=(1, 4), K_=K, D_=D):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K_)
    fs.write("distortion_coefficients", D_.reshape(d_shape))
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.release()


@pytest.mark.parametrize("name,d_shape", [("c.yaml", (1, 4)), ("c.yml", (4, 1)), ("c.json", (4,))])
def test_reads_what_cv2_writes_and_projects_like_cv2(tmp_path, name, d_shape):
    _cv_write(tmp_path / name, d_shape)
    cam = read_opencv_fisheye(tmp_path / name, F64)
    assert (cam.width, cam.height) == (640, 480)
    rng = np.random.default_rng(0)
    th = np.radians(rng.uniform(0, 80, 200))
    ph = rng.uniform(-np.pi, np.pi, 200)
    X = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    ref, _ = cv2.fisheye.projectPoints(X[None], np.zeros(3), np.zeros(3), K, D)
    uv, valid = cam.project(torch.from_numpy(X))
    assert bool(valid.all())
    np.testing.assert_allclose(uv.numpy(), ref[0], atol=1e-9, rtol=0)


@pytest.mark.parametrize("name", ["out.yaml", "out.json"])
def test_cv2_reads_what_we_write(tmp_path, name):
    _cv_write(tmp_path / "in.yaml")
    cam = read_opencv_fisheye(tmp_path / "in.yaml", F64)
    write_opencv_fisheye(tmp_path / name, cam)
    fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().reshape(-1), D)
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()
    back = read_opencv_fisheye(tmp_path / name, F64)
    for n, t in cam.params().items():
        assert torch.equal(back.params()[n], t)
    assert isinstance(load_cameras(tmp_path / name, F64)["cam0"], type(cam))


def test_bad_files(tmp_path):
    _cv_write(tmp_path / "radtan.yaml", (1, 5), D_=np.array([0.1, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="5 distortion coefficients"):
        read_opencv_fisheye(tmp_path / "radtan.yaml")
    (tmp_path / "nosize.json").write_text(
        '{"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "D": [0, 0, 0, 0]}'
    )
    with pytest.raises(ValueError, match="no image size"):
        read_opencv_fisheye(tmp_path / "nosize.json")
    (tmp_path / "nok.json").write_text('{"D": [0, 0, 0, 0]}')
    with pytest.raises(ValueError, match="none of the keys"):
        read_opencv_fisheye(tmp_path / "nok.json")
    (tmp_path / "broken.yaml").write_text("camera_matrix: [1, 2\n")
    with pytest.raises(ValueError, match="cannot parse"):
        read_opencv_fisheye(tmp_path / "broken.yaml")
