"""Loader workers: they persist across epochs, follow the sampler's epoch and skip, and a run with
workers takes exactly the steps of a run without them (also across a resume)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest
import torch
from test_training_support import mlp_config, toy_root
from torch.utils.data import Dataset

from egogeom_models.data import PREFETCH_BATCHES, ResumableSampler, make_loader
from egogeom_models.training import train


class _WhoServes(Dataset):
    """Item ``i``: its index and the id of the process that built it."""

    def __len__(self) -> int:
        return 12

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"index": torch.tensor(i), "pid": torch.tensor(os.getpid())}


def test_workers_persist_and_follow_the_sampler() -> None:
    sampler = ResumableSampler(12, seed=3)
    loader = make_loader(_WhoServes(), sampler, 3, num_workers=2)
    assert loader.persistent_workers and loader.prefetch_factor == PREFETCH_BATCHES
    seen = []
    for epoch, skip in ((0, 0), (1, 0), (2, 6)):
        sampler.set_epoch(epoch, skip)
        batches = list(loader)
        assert torch.cat([b["index"] for b in batches]).tolist() == sampler.indices()[skip:]
        seen.append({int(p) for b in batches for p in b["pid"]})
    assert len(seen[0]) == 2 and seen[0] == seen[1] == seen[2] and os.getpid() not in seen[0]
    single = make_loader(_WhoServes(), sampler, 3)  # no workers: nothing to keep
    assert not single.persistent_workers


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toy"), n_actors=3, n_frames=24)


def test_a_run_with_workers_takes_the_same_steps(root: Path, tmp_path: Path) -> None:
    plain = train(mlp_config(root, tmp_path / "plain", epochs=2))
    cfg = mlp_config(root, tmp_path / "w", epochs=2)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, num_workers=2))
    assert [h["loss"] for h in train(cfg).history] == [h["loss"] for h in plain.history]
    # stopped mid-epoch 1 and resumed with workers: the loader starts at the saved batch
    train(dataclasses.replace(cfg, out=tmp_path / "p", max_steps=30))
    rest = train(dataclasses.replace(cfg, out=tmp_path / "p", resume=True))
    assert [h["loss"] for h in rest.history] == [h["loss"] for h in plain.history[30:]]
