"""The reader interface: FrameDataset reads any DatasetReader; MemoryReader serves memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from egogeom.io import DatasetError, DatasetReader, FrameDataset, FrameReader, MemoryReader
from egogeom.io.toy import write_toy_dataset

SEQS = ("actor00_seq1", "actor01_seq1")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("ds")
    write_toy_dataset(
        r, sequences=SEQS, actions=("walk", "jump"), n_frames=9, image_size=(24, 16), seed=2
    )
    return r


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
        elif k == "cameras":
            for n, t in a[k].params().items():
                assert torch.equal(t, b[k].params()[n]), n
        else:
            assert a[k] == b[k], k


def test_both_readers_implement_the_interface(root):
    assert isinstance(FrameReader(root), DatasetReader)
    assert isinstance(MemoryReader.from_reader(FrameReader(root)), DatasetReader)
    assert not isinstance(object(), DatasetReader)


@pytest.mark.parametrize("views", [("left", "right"), ("right",)])
def test_a_memory_copy_gives_the_same_windows_as_the_files(root, views):
    mem = MemoryReader.from_reader(FrameReader(root), images=True)
    kw = dict(window=3, undersample=2, views=views, images=True, image_size=(12, 8))
    disk = FrameDataset(root, **kw)
    memory = FrameDataset(mem, **kw)
    assert len(disk) == len(memory) > 0
    for i in (0, len(disk) // 2, len(disk) - 1):
        _same(disk[i], memory[i])


def test_a_reader_without_images_serves_everything_else(root):
    mem = MemoryReader.from_reader(FrameReader(root))
    item = FrameDataset(mem, window=2)[0]
    assert item["joints_cam"].shape == (2, 2, 15, 3) and "images" not in item
    with pytest.raises(DatasetError, match="no images"):
        FrameDataset(mem, images=True)[0]


def test_memory_reader_validates_what_it_is_given(root):
    disk = FrameReader(root)
    metas = {s: disk.meta(s) for s in SEQS}
    walk = disk.action(SEQS[0], "walk")
    short = dataclasses.replace(
        walk, joints_cam={**walk.joints_cam, "egocam_left": walk.joints_cam["egocam_left"][:-1]}
    )
    with pytest.raises(DatasetError, match="joints_cam"):
        MemoryReader(metas, {(SEQS[0], "walk"): short})
    no_right = dataclasses.replace(walk, masks={"egocam_left": walk.masks["egocam_left"]})
    with pytest.raises(DatasetError, match="masks has no view 'egocam_right'"):
        MemoryReader(metas, {(SEQS[0], "walk"): no_right})
    with pytest.raises(DatasetError, match="without meta"):
        MemoryReader({}, {(SEQS[0], "walk"): walk})
    bad = np.zeros((walk.n_frames, 2, 16, 24, 3), np.float32)
    with pytest.raises(DatasetError, match="uint8"):
        MemoryReader(metas, {(SEQS[0], "walk"): walk}, {(SEQS[0], "walk"): bad})
    mem = MemoryReader(metas, {(SEQS[0], "walk"): walk})
    assert mem.sequences() == sorted(SEQS) and mem.actions(SEQS[1]) == []
    with pytest.raises(DatasetError, match="unknown sequence"):
        mem.meta("nobody")
    with pytest.raises(DatasetError, match="no action"):
        mem.action(SEQS[0], "jump")


def test_dataset_checks_a_given_reader(root):
    mem = MemoryReader.from_reader(FrameReader(root, views=("left",)))
    with pytest.raises(ValueError, match="serves"):
        FrameDataset(mem, views=("left", "right"))
    with pytest.raises(ValueError, match="calib_size"):
        FrameDataset(mem, views=("left",), calib_size=(24, 16))
    with pytest.raises(TypeError, match="root"):
        FrameDataset(3.0)  # type: ignore[arg-type]
    assert len(FrameDataset(mem, views=("left",), cache_size=5)) > 0 and mem.cache_size == 5
