"""egogeom.io.formats.load_cameras: one call for every calibration format, picked from the file."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egogeom.cameras import EUCM, KannalaBrandt, OCam
from egogeom.io.formats import (
    camera_to_colmap,
    load_cameras,
    ocam_from_toolbox,
    write_basalt_calibration,
    write_colmap_cameras,
    write_kalibr_camchain,
    write_ocamcalib_txt,
)

F64 = torch.float64


def _kb():
    K = torch.tensor([[190.0, 0, 319.5], [0, 191.0, 239.0], [0, 0, 1]], dtype=F64)
    return KannalaBrandt.from_K_d(K, torch.tensor([0.02, -0.004, 5e-4, -4e-5], dtype=F64), 640, 480)


def _same(a, b):
    assert type(a) is type(b) and (a.width, a.height) == (b.width, b.height)
    for n, t in a.params().items():
        torch.testing.assert_close(b.params()[n], t, atol=1e-9, rtol=0)


def test_each_format_is_recognised(tmp_path):
    kb = _kb()
    t = lambda *v: [torch.tensor(x, dtype=F64) for x in v]  # noqa: E731
    a, b = t(0.6, 1.1)
    eucm = EUCM(*t(250.0, 251.0, 319.5, 239.5), alpha=a, beta=b, width=640, height=480)
    write_kalibr_camchain(tmp_path / "camchain.yaml", [kb, eucm], [np.eye(4)])
    got = load_cameras(tmp_path / "camchain.yaml", F64)
    assert list(got) == ["cam0", "cam1"]
    _same(kb, got["cam0"])
    _same(eucm, got["cam1"])
    write_basalt_calibration(tmp_path / "calibration.json", [kb], [np.eye(4)])
    _same(kb, load_cameras(tmp_path / "calibration.json", F64)["cam0"])
    cams = {7: camera_to_colmap(kb, 7), 9: camera_to_colmap(eucm, 9)}
    for name in ("cameras.txt", "cameras.bin"):
        write_colmap_cameras(tmp_path / name, cams)
        got = load_cameras(tmp_path / name, F64)
        assert list(got) == ["7", "9"]
        _same(kb, got["7"])
    oc = ocam_from_toolbox(
        [-290.0, 0.0, 1.6e-3, -3.5e-6, 8e-9], [430.0, 220.0, -30.0, 42.0], 390.9, 423.7,
        0.9991, -3e-4, -7e-5, 800, 848, dtype=F64,
    )  # fmt: skip
    write_ocamcalib_txt(tmp_path / "calib_results.txt", oc)
    got = load_cameras(tmp_path / "calib_results.txt", F64)["cam0"]
    assert isinstance(got, OCam) and got.width == 848
    oc.to_json(tmp_path / "ocam.json")
    assert isinstance(load_cameras(tmp_path / "ocam.json", F64)["cam0"], OCam)


def test_unknown_files_are_refused(tmp_path):
    (tmp_path / "x.json").write_text('{"fx": 1}')
    with pytest.raises(ValueError, match="not basalt"):
        load_cameras(tmp_path / "x.json")
    (tmp_path / "x.cfg").write_text("fx = 1\n")
    with pytest.raises(ValueError, match="unknown calibration format"):
        load_cameras(tmp_path / "x.cfg")
    with pytest.raises(ValueError, match="no such calibration file"):
        load_cameras(tmp_path / "missing.yaml")
