"""Cross-training caching: fold bookkeeping, the cache files, CachedPredictions, a refiner
trained on the cache, and resume of a caching run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from test_training_support import MLP2D, mlp_config, toy_root

from egogeom.io import DatasetError, FrameDataset, list_actions
from egogeom_models.caching import cache_dir, cross_train_cache, read_cache, write_cache
from egogeom_models.config import preset
from egogeom_models.data import CachedPredictions
from egogeom_models.training import train

N_ACTORS, N_FRAMES = 5, 12


@pytest.fixture(scope="module")
def cached(tmp_path_factory: pytest.TempPathFactory):
    """A k=2 caching run over 4 training actors + 1 test actor, with models that record what
    they were trained on."""
    tmp = tmp_path_factory.mktemp("cache")
    root = toy_root(tmp, n_actors=N_ACTORS, n_frames=N_FRAMES)
    cfg = mlp_config(root, tmp / "runs", epochs=1, test_actors=("actor04",))
    cfg = dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, cache_root=tmp / "cache", cache_name="mlp")
    )
    models: list[MLP2D] = []

    def factory() -> MLP2D:
        models.append(MLP2D())
        return models[-1]

    report = cross_train_cache(cfg, k=2, model_factory=factory)
    return cfg, report, models


def test_folds_and_runs_are_disjoint_by_actor(cached) -> None:
    cfg, rep, models = cached
    assert rep.test == ["actor04_seq1"]
    assert sorted(s for f in rep.folds for s in f) == [f"actor{i:02d}_seq1" for i in range(4)]
    assert list(rep.trained_on) == ["fold0", "fold1", "final"]
    for i, held in enumerate(rep.folds):
        assert not set(held) & set(rep.trained_on[f"fold{i}"])
    assert sorted(rep.trained_on["final"]) == sorted(s for f in rep.folds for s in f)
    # the models really trained on exactly their sequences (and never on the test actor)
    assert [m.seen for m in models] == [set(rep.trained_on[r]) for r in rep.trained_on]
    assert all("actor04_seq1" not in m.seen for m in models)


def test_every_cached_prediction_comes_from_a_model_that_never_saw_its_sequence(cached) -> None:
    cfg, rep, _ = cached
    cache_root = cfg.data.cache_root
    n = 0
    for s in [*rep.test, *(x for f in rep.folds for x in f)]:
        for a in list_actions(cfg.data.root, s):
            joints, frames, meta = read_cache(cache_dir(cache_root, s, a, "mlp"))
            assert s not in meta["trained_on"] and "actor04_seq1" not in meta["trained_on"]
            assert meta["trained_on"] == sorted(rep.trained_on[meta["run"]])
            assert (meta["run"] == "final") == (s in rep.test)
            assert joints.shape == (N_FRAMES, 1, 15, 3) and joints.dtype == np.float32
            assert np.array_equal(frames, np.arange(N_FRAMES))
            n += 1
    assert n == N_ACTORS * 2
    assert not (Path(cfg.data.root) / "actor00_seq1" / "actions" / "walk" / "cache").exists()


def test_cached_predictions_view_and_leak_guard(cached, tmp_path: Path) -> None:
    cfg, rep, _ = cached
    frames = FrameDataset(cfg.data.root, sequences=["actor00_seq1"], views=("left",), window=3)
    view = CachedPredictions(frames, "mlp", cfg.data.cache_root)
    item = view[4]
    assert item["initial_cam"].shape == (3, 15, 3)
    joints, _, _ = read_cache(cache_dir(cfg.data.cache_root, "actor00_seq1", item["action"], "mlp"))
    np.testing.assert_array_equal(item["initial_cam"].numpy(), joints[item["frames"].numpy(), 0])
    assert view.meta("actor00_seq1", "walk")["run"] == "fold0"
    # a cache produced by a model trained on the sequence is refused
    for a in ("walk", "jump"):
        d = cache_dir(tmp_path, "actor00_seq1", a, "bad")
        write_cache(d, joints, np.arange(N_FRAMES), {"trained_on": ["actor00_seq1"]})
    with pytest.raises(DatasetError, match="trained on"):
        CachedPredictions(frames, "bad", tmp_path)[0]
    with pytest.raises(DatasetError, match="no cached predictions"):
        CachedPredictions(frames, "missing", tmp_path)


def test_a_second_caching_run_recomputes_nothing(cached) -> None:
    cfg, rep, _ = cached
    again = cross_train_cache(cfg, k=2, model_factory=MLP2D)
    assert again.written == {"fold0": [], "fold1": [], "final": []}
    assert again.final_checkpoint == rep.final_checkpoint


def test_refiner_trains_on_the_cache_only(cached, tmp_path: Path) -> None:
    cfg, rep, _ = cached
    base = preset("tiny", "refiner")
    data = dataclasses.replace(
        base.data,
        root=cfg.data.root,
        test_actors=("actor04",),
        cache_root=cfg.data.cache_root,
        cache_name="mlp",
    )
    rcfg = dataclasses.replace(
        base,
        data=data,
        out=tmp_path / "refiner",
        optim=dataclasses.replace(base.optim, epochs=8, lr=3e-3),
    )
    res = train(rcfg, eval_sequences=rep.test)
    losses = [h["loss"] for h in res.history]
    assert np.mean(losses[-3:]) < np.mean(losses[:3])
    assert res.eval is not None and res.eval["MPJPE"] > 0
    meta = json.loads((tmp_path / "refiner" / "config.json").read_text())
    assert meta["model"]["model"] == "refiner"


def test_write_cache_validates(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="joints_cam"):
        write_cache(tmp_path, np.zeros((3, 15, 3)), np.arange(3), {})
    with pytest.raises(ValueError, match="NaN"):
        write_cache(tmp_path, np.full((3, 1, 15, 3), np.nan), np.arange(3), {})


@pytest.mark.slow  # 14-50 s: make test-all (CI) runs it
def test_parallel_runs_write_the_same_cache_as_sequential_ones(tmp_path: Path) -> None:
    root = toy_root(tmp_path / "data", n_actors=N_ACTORS, n_frames=N_FRAMES)
    caches = {}
    for jobs in (1, 2):
        cfg = mlp_config(root, tmp_path / f"runs{jobs}", epochs=1, test_actors=("actor04",))
        data = dataclasses.replace(cfg.data, cache_root=tmp_path / f"cache{jobs}", cache_name="m")
        cfg = dataclasses.replace(cfg, data=data, num_threads=1)
        rep = cross_train_cache(cfg, k=2, model_factory=MLP2D, jobs=jobs)
        assert sorted(rep.written) == ["final", "fold0", "fold1"]
        final = tmp_path / f"runs{jobs}" / "final"
        assert rep.final_checkpoint == final / "checkpoints" / "last.pt"
        caches[jobs] = {
            (s, a): read_cache(cache_dir(data.cache_root, s, a, "m"))
            for s, a in (x for r in rep.written.values() for x in r)
        }
    assert caches[1].keys() == caches[2].keys() and len(caches[1]) == N_ACTORS * 2
    for key, (j1, f1, m1) in caches[1].items():
        j2, f2, m2 = caches[2][key]
        np.testing.assert_array_equal(j1, j2)  # same runs, same bits, whichever process
        np.testing.assert_array_equal(f1, f2)
        assert m1["trained_on"] == m2["trained_on"] and m1["run"] == m2["run"]
    with pytest.raises(ValueError, match="jobs"):
        cross_train_cache(cfg, k=2, model_factory=MLP2D, jobs=0)
