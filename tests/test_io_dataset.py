"""FrameDataset windows (undersample, stride), splits by actor/action, collate batching cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from torch.utils.data import DataLoader

from egogeom.cameras import KannalaBrandt
from egogeom.io import (
    FrameDataset,
    actor_of,
    collate,
    folds_by_actor,
    num_windows,
    split_by_action,
    split_by_actor,
)
from egogeom.io.toy import write_toy_dataset
from egogeom.skeleton import FRAME69

SEQS = ("actor00_seq1", "actor00_seq2", "actor01_seq1", "actor02_seq3", "test_actor00_seq1")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("ds")
    write_toy_dataset(
        r, sequences=SEQS, actions=("walk", "jump"), n_frames=11, image_size=(24, 16), seed=4
    )
    return r


@given(n=st.integers(0, 60), T=st.integers(1, 8), k=st.integers(1, 4), s=st.integers(1, 5))
def test_num_windows_matches_brute_force(n, T, k, s):
    starts = [a for a in range(n) if a + k * (T - 1) < n and a % s == 0]
    assert num_windows(n, T, k, s) == len(starts)


@pytest.mark.parametrize(
    ("T", "k", "s"), [(1, 1, 1), (3, 2, 2), (4, 3, 1), (11, 1, 1), (6, 2, 5), (12, 1, 1)]
)
def test_window_frames_first_last_and_length(root, T, k, s):
    ds = FrameDataset(
        root, sequences=["actor01_seq1"], window=T, undersample=k, stride=s, cameras=False
    )
    per_action = num_windows(11, T, k, s)
    assert len(ds) == 2 * per_action
    if per_action == 0:
        with pytest.raises(IndexError):
            ds[0]
        return
    first = ds[0]
    np.testing.assert_array_equal(first["frames"].numpy(), k * np.arange(T))
    assert first["action"] == "jump" and first["joints_world"].shape == (T, 15, 3)
    last_of_first_action = ds[per_action - 1]
    assert last_of_first_action["action"] == "jump"
    np.testing.assert_array_equal(
        last_of_first_action["frames"].numpy(), (per_action - 1) * s + k * np.arange(T)
    )
    assert int(last_of_first_action["frames"][-1]) <= 10
    assert ds[per_action]["action"] == "walk" and int(ds[per_action]["frames"][0]) == 0
    assert ds[-1]["action"] == "walk"
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_window_content_is_consecutive_slices(root):
    full = FrameDataset(
        root, sequences=["actor00_seq1"], actions=["walk"], window=11, cameras=False
    )[0]
    ds = FrameDataset(
        root,
        sequences=["actor00_seq1"],
        actions=["walk"],
        window=3,
        undersample=2,
        stride=3,
        cameras=False,
    )
    for i in range(len(ds)):
        item = ds[i]
        f = item["frames"]
        for key in (
            "joints_world",
            "joints_cam",
            "joints_2d",
            "masks",
            "T_world_cam",
            "T_world_middle_tracked",
        ):
            torch.testing.assert_close(item[key], full[key][f])
        torch.testing.assert_close(item["T_middle_cam"], full["T_middle_cam"])


def test_actor_parsing():
    assert actor_of("actor03_seq2") == "actor03"
    assert actor_of("test_actor00_seq1") == "test_actor00"
    with pytest.raises(ValueError, match="actorNN_seqK"):
        actor_of("walk")


def test_split_by_actor_never_mixes_actors(root):
    train, test = split_by_actor(root, ["actor00", 2])
    assert sorted(test) == ["actor00_seq1", "actor00_seq2", "actor02_seq3"]
    assert sorted(train) == ["actor01_seq1", "test_actor00_seq1"]
    assert {actor_of(s) for s in train}.isdisjoint({actor_of(s) for s in test})
    tr = FrameDataset(root, sequences=train, window=2, cameras=False)
    te = FrameDataset(root, sequences=test, window=2, cameras=False)
    a_tr = {actor_of(tr.locate(i)[0]) for i in range(len(tr))}
    a_te = {actor_of(te.locate(i)[0]) for i in range(len(te))}
    assert a_tr.isdisjoint(a_te) and len(tr) + len(te) == len(
        FrameDataset(root, window=2, cameras=False)
    )
    with pytest.raises(ValueError, match="actor09"):
        split_by_actor(root, ["actor09"])


def test_split_by_actor_numbers_match_any_padding(tmp_path):
    # datasets of more than 100 actors pad to 3 digits: the number 7 is actor007 there
    seqs = ("actor007_seq1", "actor070_seq1", "actor100_seq1")
    write_toy_dataset(tmp_path, sequences=seqs, actions=("walk",), n_frames=3, image_size=(8, 8))
    assert split_by_actor(tmp_path, [7, 100])[1] == ["actor007_seq1", "actor100_seq1"]
    with pytest.raises(ValueError, match="actor08"):
        split_by_actor(tmp_path, [8])


def test_folds_by_actor_partition(root):
    folds = folds_by_actor(root, 3)
    assert sorted(s for f in folds for s in f) == sorted(SEQS)
    actors = [{actor_of(s) for s in f} for f in folds]
    for i in range(3):
        for j in range(i + 1, 3):
            assert actors[i].isdisjoint(actors[j])
    with pytest.raises(ValueError, match="folds"):
        folds_by_actor(root, 9)


def test_split_by_action(root):
    train, test = split_by_action(root, ["jump"])
    assert all(a == "walk" for _, a in train) and all(a == "jump" for _, a in test)
    assert len(test) == len(SEQS)
    ds = FrameDataset(root, actions=test, window=5, cameras=False)
    assert {ds.locate(i)[1] for i in range(len(ds))} == {"jump"}
    with pytest.raises(ValueError, match="dance"):
        split_by_action(root, ["dance"])


def test_collate_batches_cameras_and_tensors(root):
    ds = FrameDataset(root, window=3, stride=4, images=True, decoder="pil")
    items = [ds[0], ds[len(ds) // 2], ds[len(ds) - 1]]
    b = collate(items)
    assert isinstance(b["cameras"], KannalaBrandt) and b["cameras"].batch_shape == (3, 2)
    assert b["joints_cam"].shape == (3, 3, 2, 15, 3) and b["images"].shape == (3, 3, 2, 3, 16, 24)
    assert b["T_middle_cam"].shape == (3, 2, 4, 4) and b["masks"].dtype == torch.bool
    assert b["sequence"] == [it["sequence"] for it in items]
    # batched cameras project each item's joints as the item's own cameras do
    uv_b, _ = b["cameras"].unsqueeze(1).project(b["joints_cam"])
    for i, it in enumerate(items):
        uv_i, _ = it["cameras"].unsqueeze(0).project(it["joints_cam"])
        torch.testing.assert_close(uv_b[i], uv_i)
    with pytest.raises(ValueError, match="at least one"):
        collate([])


def test_dataloader_with_workers_and_transform(root):
    def tf(item):
        item["n"] = torch.tensor(len(item["frames"]))
        return item

    ds = FrameDataset(root, sequences=["actor01_seq1"], window=2, stride=3, transform=tf)
    dl = DataLoader(ds, batch_size=4, collate_fn=collate, num_workers=1)
    batches = list(dl)
    assert sum(b["joints_world"].shape[0] for b in batches) == len(ds)
    assert (batches[0]["n"] == 2).all() and batches[0]["cameras"].batch_shape[-1] == 2


def test_views_joints_and_argument_errors(root):
    ds = FrameDataset(root, window=1, views=("right",), joints=["LeftFoot", "Hips"], cameras=False)
    item = ds[0]
    assert item["joints_cam"].shape == (1, 1, 2, 3)
    full = FrameDataset(root, window=1, joints="all", cameras=False)[0]
    torch.testing.assert_close(
        item["joints_cam"][:, 0],
        full["joints_cam"][:, 1, [FRAME69.index("LeftFoot"), FRAME69.index("Hips")]],
    )
    with pytest.raises(ValueError, match="window"):
        FrameDataset(root, window=0)
    with pytest.raises(ValueError, match="views"):
        FrameDataset(root, views=("middle",))
    with pytest.raises(ValueError, match="image_size"):
        FrameDataset(root, image_size=(0, 3))
    bad = FrameDataset(root, joints=["Tail"], cameras=False)
    with pytest.raises(ValueError, match="Tail"):
        bad[0]


def test_pickled_dataset_starts_with_empty_caches(root):
    import pickle

    ds = FrameDataset(root, window=2)
    a = ds[0]
    clone = pickle.loads(pickle.dumps(ds))
    assert clone._prepared == {} and clone.reader._actions == {} and len(clone) == len(ds)
    torch.testing.assert_close(clone[0]["joints_world"], a["joints_world"])


def test_default_cache_holds_every_action_so_epochs_read_no_file_again(root, monkeypatch):
    import egogeom.io.files as files_module

    ds = FrameDataset(root, window=2)
    assert ds.reader.cache_size == len(ds.keys) >= 4
    order = np.random.default_rng(0).permutation(len(ds))
    for i in order:
        ds[int(i)]
    calls = []
    real = files_module.np.load
    monkeypatch.setattr(files_module.np, "load", lambda *a, **k: calls.append(a) or real(*a, **k))
    for i in order[::-1]:  # a second, shuffled epoch
        ds[int(i)]
    assert calls == []
    small = FrameDataset(root, window=2, cache_size=1)
    assert small.reader.cache_size == 1


def test_readers_share_decoded_actions_until_a_file_changes(tmp_path):
    from egogeom.io import layout
    from egogeom.io.reader import FrameReader, shared_action

    write_toy_dataset(tmp_path, sequences=("actor00_seq1",), actions=("walk",), n_frames=4)
    a = FrameReader(tmp_path).action("actor00_seq1", "walk")
    b = FrameReader(tmp_path).action("actor00_seq1", "walk")
    assert a is b  # a second reader (a second run in the process) decodes nothing
    assert not a.joints_3d.flags.writeable and not a.poses["egocam_left"].flags.writeable
    path = layout.joints_3d_path(layout.action_dir(tmp_path, "actor00_seq1", "walk"))
    moved = np.load(path)["translations"] + 1.0
    np.savez(path, translations=moved)  # rewritten: a new modification time and the new values
    c = shared_action(tmp_path, "actor00_seq1", "walk")
    assert c is not a and np.array_equal(c.joints_3d, moved)


def test_shared_actions_stay_within_their_byte_budget(tmp_path, monkeypatch):
    from egogeom.io import reader as reader_module

    write_toy_dataset(tmp_path, sequences=("actor00_seq1",), actions=("walk", "jump"), n_frames=4)
    walk = reader_module.shared_action(tmp_path, "actor00_seq1", "walk")
    monkeypatch.setattr(reader_module, "SHARED_BYTES", 1)  # room for the newest action only
    reader_module.shared_action(tmp_path, "actor00_seq1", "jump")
    again = reader_module.shared_action(tmp_path, "actor00_seq1", "walk")
    assert again is not walk and np.array_equal(again.joints_3d, walk.joints_3d)
    assert reader_module._shared_bytes[0] == sum(a.nbytes for a in reader_module._arrays(again))
