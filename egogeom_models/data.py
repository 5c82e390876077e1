"""Datasets and loaders for training: frames (with images) for first-stage models, cached
predictions for refiners, resumable (distributed) samplers and worker seeding.

* :func:`build_dataset` — a :class:`egogeom.io.FrameDataset` configured by a
  :class:`~egogeom_models.config.DataConfig`, wrapped in :class:`CachedPredictions` when the model
  reads ``initial_cam`` or ``initial_views``.
* :class:`CachedPredictions` — adds ``initial_cam`` (T, J, 3), the cached left-camera prediction
  of a first-stage model (written by :mod:`egogeom_models.caching`, stored as
  :mod:`egogeom_models.cache_store` lays out), and ``initial_views`` (T, V, J, 3), every cached
  view in its own camera frame (V = 2 for a stereo backbone, 1 for a monocular one), to every
  item, and refuses an item whose sequence the producing model was trained on (no leak from
  training into the cache) unless the cache declares itself in-sample.
* :func:`split_sequences` — the ``(train, val, test)`` sequences of a data config, by actor.
* :class:`ResumableSampler` — the shuffled (and, under DDP, sharded) order of an epoch is a pure
  function of ``(seed, epoch)``, and an epoch can start at any batch: exact resume mid-epoch.
"""

from __future__ import annotations

import random
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset, Sampler

from egogeom.io import DatasetError, FrameDataset, actor_of, collate, mirror_item, split_by_actor
from egogeom_models.cache_store import PREDICTIONS, cache_dir, read_cache

__all__ = [
    "CachedPredictions",
    "MemoizedItems",
    "MirroredViews",
    "ResumableSampler",
    "build_dataset",
    "model_needs",
    "make_loader",
    "seed_worker",
    "jointset_name",
    "split_sequences",
]


def split_sequences(data: Any) -> tuple[list[str], list[str], list[str]]:
    """``(train, val, test)`` sequences: test = the test actors', val = the validation actors'
    (from the rest), train = everything else. Disjoint by actor by construction."""
    rest, test = split_by_actor(data.root, data.test_actors)
    if data.val_actors:
        overlap = set(data.val_actors) & set(data.test_actors)
        if overlap:
            raise ValueError(f"data.val_actors: {sorted(overlap)} are also test actors")
        val = [s for s in rest if actor_of(s) in set(data.val_actors)]
        missing = set(data.val_actors) - {actor_of(s) for s in val}
        if missing:
            raise ValueError(f"data.val_actors: {sorted(missing)} not among the training actors")
        rest = [s for s in rest if s not in val]
    else:
        val = []
    return rest, val, test


def jointset_name(joints: str) -> str:
    """The :mod:`egogeom.skeleton` joint set of a ``FrameDataset(joints=...)`` selection."""
    return "frame69" if joints == "all" else joints


class CachedPredictions(Dataset):
    """A :class:`FrameDataset` whose items also carry the cached predictions of a first-stage
    model for the item's frames: ``initial_views`` (T, V, J, 3), every cached view in its own
    camera frame (view 0: left), and ``initial_cam`` (T, J, 3), the left view alone.

    The leak guard refuses an item whose sequence is in the cache sidecar's ``trained_on``. A
    cache written deliberately from a model's own training sequences (the ablation's rows
    "without cross-training") says so with ``"in_sample": true`` in its sidecar; only such a
    cache passes the guard for those sequences, so an accidental leak still fails loudly.

    Args:
        frames: the underlying dataset (any window; its joint selection must match the cache's).
        name: the cache name (``actions/<action>/cache/<name>/``).
        cache_root: a separate cache root mirroring the dataset layout; ``None``: the dataset
            folder itself (the reference layout).
        check_leak: refuse items whose sequence is among the producing model's training
            sequences (the sidecar's ``trained_on``), unless the sidecar says ``in_sample``.
    """

    def __init__(
        self,
        frames: FrameDataset,
        name: str,
        cache_root: Path | str | None = None,
        *,
        check_leak: bool = True,
    ) -> None:
        self.frames, self.name, self.check_leak = frames, name, check_leak
        self.cache_root = Path(cache_root) if cache_root is not None else frames.reader.root
        self._read = read_cache
        self._dirs = {k: cache_dir(self.cache_root, k[0], k[1], name) for k in frames.keys}
        missing = [k for k, d in self._dirs.items() if not (d / PREDICTIONS).is_file()]
        if missing:
            more = " ..." if len(missing) > 4 else ""
            raise DatasetError(
                self.cache_root,
                f"no cached predictions {name!r} for {missing[:4]}{more}"
                " (run the cross-training cache first: egogeom-models cache ...)",
            )
        self._loaded: dict[tuple[str, str], tuple[torch.Tensor, np.ndarray, dict]] = {}

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def keys(self) -> list[tuple[str, str]]:
        return self.frames.keys

    def locate(self, index: int) -> tuple[str, str, np.ndarray]:
        """``(sequence, action, frame indices (T,))`` of item ``index`` (the frames' own)."""
        return self.frames.locate(index)

    def meta(self, sequence: str, action: str) -> dict[str, Any]:
        """The sidecar of one action's cache (fold, trained_on, config hash, ...)."""
        return self._load(sequence, action)[2]

    def _load(self, sequence: str, action: str) -> tuple[torch.Tensor, np.ndarray, dict]:
        key = (sequence, action)
        hit = self._loaded.get(key)
        if hit is None:
            joints, frames, meta = self._read(self._dirs[key])
            n = self.frames.reader.n_frames(sequence, action)
            lookup = np.full(n, -1, dtype=np.int64)
            ok = (frames >= 0) & (frames < n)
            lookup[frames[ok]] = np.nonzero(ok)[0]
            # (n, V, J, 3): every cached view (a monocular cache has V = 1)
            hit = (torch.from_numpy(joints).to(self.frames.dtype), lookup, meta)
            self._loaded[key] = hit
        return hit

    def __getitem__(self, index: int) -> dict[str, Any]:
        item = self.frames[index]
        seq, act = item["sequence"], item["action"]
        joints, lookup, meta = self._load(seq, act)
        in_sample = meta.get("in_sample") is True
        if self.check_leak and not in_sample and seq in meta.get("trained_on", ()):
            raise DatasetError(
                self._dirs[(seq, act)],
                f"cached predictions {self.name!r} for {seq} come from a model trained on {seq}",
            )
        rows = lookup[item["frames"].numpy()]
        if (rows < 0).any():
            raise DatasetError(
                self._dirs[(seq, act)],
                f"frames {item['frames'][torch.from_numpy(rows < 0)].tolist()} of {seq}/{act} "
                "have no cached prediction",
            )
        init = joints.index_select(0, torch.from_numpy(rows))  # (T, V, J, 3)
        J = item["joints_world"].shape[-2]
        if init.ndim != 4 or init.shape[-2] != J:
            raise DatasetError(
                self._dirs[(seq, act)],
                f"cached predictions have {init.shape[-2]} joints, the dataset selects {J}",
            )
        item["initial_views"] = init
        item["initial_cam"] = init[:, 0]
        return item


def model_needs(model: Any) -> dict[str, bool]:
    """``build_dataset`` flags from a model's ``inputs`` and ``targets``: images, cached
    predictions, cameras (also when only the loss reads them, e.g. to project 2D targets)."""
    inputs: frozenset[str] = getattr(model, "inputs", frozenset())
    targets: frozenset[str] = getattr(model, "targets", frozenset())
    return {
        "images": "images" in inputs,
        "cached": "initial_cam" in inputs or "initial_views" in inputs,
        "cameras": "cameras" in inputs | targets,
    }


class MirroredViews(Dataset[dict[str, Any]]):
    """Items of a :class:`FrameDataset` mirrored left-right (:func:`egogeom.io.mirror_item`)."""

    def __init__(self, frames: FrameDataset, joints: str) -> None:
        self.frames, self.joints = frames, jointset_name(joints)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return mirror_item(self.frames[index], self.joints)


def build_dataset(
    data: Any,
    sequences: Sequence[str] | None,
    *,
    images: bool,
    cached: bool = False,
    cameras: bool = True,
    train: bool = False,
) -> FrameDataset | CachedPredictions | ConcatDataset[dict[str, Any]]:
    """The training/evaluation dataset of a :class:`~egogeom_models.config.DataConfig`.

    Args:
        data: the data config (root, window, views, image size, cache name/root, ...).
        sequences: sequences to use (``None``: all).
        images: decode images (first-stage models); refiners do not need them.
        cached: add ``initial_cam``/``initial_views`` from the cache ``data.cache_name``.
        cameras: add the camera batch (models that do not read ``cameras`` skip its cost).
        train: the training set: with ``data.mirror_right`` it also holds every right view
            mirrored (:class:`MirroredViews` after the left views).
    """
    views = tuple(data.views)
    if not views or views[0] not in ("left", "egocam_left"):
        raise ValueError(f"data.views: view 0 must be the left camera, got {views}")
    mirror = bool(getattr(data, "mirror_right", False)) and train
    if mirror and (len(views) != 1 or cached):
        raise ValueError(
            "data.mirror_right: only for monocular first stages (views=('left',), no cache)"
        )

    def frames(views: tuple[str, ...], cams: bool) -> FrameDataset:
        return FrameDataset(
            data.root,
            sequences=sequences,
            window=data.window,
            undersample=data.undersample,
            stride=data.stride,
            joints=data.joints,
            views=views,
            images=images,
            image_size=tuple(data.image_size) if data.image_size is not None else None,
            image_cache_mb=data.image_cache_mb,
            cameras=cams,
        )

    # joints_2d of a mirrored view flip with its camera's width: mirroring always loads cameras
    ds = frames(views, cameras or mirror)
    if cached:
        return CachedPredictions(ds, data.cache_name, data.cache_root)
    if mirror:
        return ConcatDataset([ds, MirroredViews(frames(("right",), True), data.joints)])
    return ds


class MemoizedItems(Dataset[dict[str, Any]]):
    """Each item of ``dataset`` built once and served from memory afterwards, up to a budget.

    For training sets whose items are a deterministic function of the index (augmentation
    happens on the batch, in the loop): building one (slicing the action's arrays, the cached
    predictions, the windows; for image sets decoding, resizing and mirroring the frames) costs
    a large share of a small model's step, epoch after epoch. Items are kept until their tensors
    reach ``max_bytes``; later items are built on every request (``None``: no bound).
    """

    def __init__(self, dataset: Dataset[dict[str, Any]], max_bytes: int | None = None) -> None:
        if max_bytes is not None and max_bytes < 0:
            raise ValueError(f"max_bytes: expected >= 0 or None, got {max_bytes!r}")
        self.dataset = dataset
        self.max_bytes = max_bytes
        self.nbytes = 0
        self._items: dict[int, dict[str, Any]] = {}

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> dict[str, Any]:
        hit = self._items.get(index)
        if hit is None:
            hit = self.dataset[index]
            size = sum(v.nbytes for v in hit.values() if isinstance(v, torch.Tensor))
            if self.max_bytes is None or self.nbytes + size <= self.max_bytes:
                self._items[index], self.nbytes = hit, self.nbytes + size
        return dict(hit)  # a shallow copy: a consumer may add or replace keys


class ResumableSampler(Sampler[int]):
    """Indices of one epoch: a permutation drawn from ``seed + epoch`` (or the identity),
    padded by wrapping to a multiple of ``num_replicas`` (or truncated with ``drop_last``), this
    rank's share ``rank::num_replicas``, minus its first ``skip`` indices.

    ``set_epoch(epoch, skip)`` selects the epoch and where it starts, so a run resumed after
    ``k`` batches of ``b`` items replays the uninterrupted order from item ``k * b`` on.
    """

    def __init__(
        self,
        n: int,
        *,
        num_replicas: int = 1,
        rank: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        if n < 1:
            raise ValueError(f"ResumableSampler: the dataset is empty (n={n})")
        if not 0 <= rank < num_replicas:
            raise ValueError(f"rank: expected 0 <= rank < {num_replicas}, got {rank}")
        self.n, self.num_replicas, self.rank = n, num_replicas, rank
        self.shuffle, self.seed, self.drop_last = shuffle, seed, drop_last
        self.epoch, self.skip = 0, 0

    def set_epoch(self, epoch: int, skip: int = 0) -> None:
        self.epoch, self.skip = int(epoch), int(skip)

    def per_rank(self) -> int:
        """Indices per rank in a full epoch."""
        if self.drop_last:
            return self.n // self.num_replicas
        return -(-self.n // self.num_replicas)

    def indices(self) -> list[int]:
        """This rank's full epoch (before ``skip``)."""
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed + self.epoch)
            order = torch.randperm(self.n, generator=g).tolist()
        else:
            order = list(range(self.n))
        total = self.per_rank() * self.num_replicas
        if total > len(order):  # wrap around as often as needed (tiny sets, many ranks)
            order = (order * (-(-total // len(order))))[:total]
        else:
            order = order[:total]
        return order[self.rank :: self.num_replicas]

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices()[self.skip :])

    def __len__(self) -> int:
        return max(self.per_rank() - self.skip, 0)


def seed_worker(worker_id: int) -> None:
    """``worker_init_fn``: numpy and ``random`` in a worker follow its torch seed (which the
    loader derives from its generator), so workers are reproducible and distinct."""
    s = torch.initial_seed() % 2**32
    np.random.seed(s)
    random.seed(s)


#: Batches each loader worker keeps ready (torch's default is 2): a GPU step of the small models
#: takes a few milliseconds, so a short stall in one worker (a slow JPEG, the disk) would idle it.
PREFETCH_BATCHES = 4


def make_loader(
    dataset: Dataset,
    sampler: ResumableSampler,
    batch_size: int,
    *,
    num_workers: int = 0,
    drop_last: bool = False,
    seed: int = 0,
    pin_memory: bool = False,
) -> DataLoader:
    """A loader over ``sampler`` with :func:`egogeom.io.collate`.

    With ``num_workers > 0`` the workers persist across epochs (iterate the same loader again
    after ``sampler.set_epoch``: the sampler runs in the main process, so each pass follows the
    sampler's current epoch and skip) and each keeps :data:`PREFETCH_BATCHES` batches queued.
    The worker seeds depend on ``(seed, sampler.epoch when the loader is built)`` only; the
    training items never draw from them (augmentation acts on the batch, in the loop), so
    results do not depend on the worker count. ``pin_memory``: page-locked batches, for CUDA.
    """
    g = torch.Generator().manual_seed(seed * 1_000_003 + sampler.epoch)
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=num_workers,
        collate_fn=collate,
        drop_last=drop_last,
        worker_init_fn=seed_worker if num_workers else None,
        generator=g,
        pin_memory=pin_memory,
        persistent_workers=num_workers > 0,
        prefetch_factor=PREFETCH_BATCHES if num_workers else None,
    )
