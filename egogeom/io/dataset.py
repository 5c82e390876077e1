"""Windows of frames from a FRAME-layout folder as a ``torch.utils.data.Dataset``, plus splits.

Window ``i`` of an action with ``n`` frames covers the frames
``start + undersample * arange(window)`` with ``start = i * stride``; an action yields
``floor((n - 1 - undersample * (window - 1)) / stride) + 1`` windows (none when it is shorter
than one window). All indices are frame numbers of the stored (original-rate) sequence.
"""

from __future__ import annotations

import re
from collections import OrderedDict
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from egogeom.io import layout
from egogeom.io.files import DatasetError, Decoder
from egogeom.io.interface import DatasetReader
from egogeom.io.meta import actor_of, list_actions, list_sequences, resolve_joints
from egogeom.io.reader import FrameReader

__all__ = [
    "FrameDataset",
    "collate",
    "split_by_actor",
    "split_by_action",
    "folds_by_actor",
    "num_windows",
]

ActionKey = tuple[str, str]


def num_windows(n_frames: int, window: int, undersample: int = 1, stride: int = 1) -> int:
    """Number of windows of ``window`` frames, ``undersample`` apart, starts ``stride`` apart."""
    span = undersample * (window - 1) + 1
    return 0 if n_frames < span else (n_frames - span) // stride + 1


def _pos_int(name: str, value: int) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


class FrameDataset(Dataset):
    """Windows of ``window`` frames of a FRAME-layout dataset.

    Args:
        root: the dataset folder (``root/<sequence>/...``, read with :class:`FrameReader`) or any
            :class:`~egogeom.io.DatasetReader` (e.g. :class:`~egogeom.io.MemoryReader`).
        sequences: sequence names to use (default: all), e.g. from :func:`split_by_actor`.
        actions: action names to keep in every sequence, or ``(sequence, action)`` pairs
            (default: all), e.g. from :func:`split_by_action`.
        window: frames per item T; undersample: step k between them; stride: step between
            window starts (in stored frames).
        joints: ``"mo2cap2"`` (15 joints, selected by name), ``"all"`` or a list of names/indices.
        views: cameras of the view axis V (``"left"``, ``"right"`` or full names).
        images: also decode the JPEG frames (``images`` (T, V, 3, H, W) uint8).
        image_size: ``(W, H)`` to resize images to; the cameras and the 2D joints follow.
        transform: callable applied to each item dict.
        dtype: floating dtype of the returned tensors and cameras.
        joint_names: names of the stored joints when the index tree holds indices only.
        calib_size: ``(W, H)`` of the stored images, used only when neither the intrinsics JSON
            nor a JPEG tells it.
        cache_size: actions whose arrays stay cached per worker (LRU). ``None`` (default): all
            of this dataset's actions -- their arrays are small (a few hundred KB per action of
            the synthetic data) and a shuffled epoch visits every action again and again, so a
            smaller LRU re-reads the npz files for nearly every item.
        image_cache_mb: budget per worker for decoded frames (LRU), so that overlapping windows
            decode each JPEG once; 0 (default) decodes every time.
        decoder: JPEG decoder, ``"auto"``, ``"pil"`` or ``"torchvision"``.
        cameras: include the ``cameras`` entry (needs only the intrinsics).

    Item (a dict):
        ``joints_world`` (T, J, 3); ``joints_cam`` (T, V, J, 3); ``joints_2d`` (T, V, J, 2) pixels;
        ``masks`` (T, V, J) bool; ``T_world_cam`` (T, V, 4, 4) ground truth; ``T_world_middle``
        (T, 4, 4) ground truth (from ``poses/egocam_middle.npz``, else ``T_world_left @
        inv(T_middle_left)``); ``T_world_cam_tracked`` (T, V, 4, 4) and ``T_world_middle_tracked``
        (T, 4, 4) on-device (VR) tracking; ``T_middle_cam`` (V, 4, 4) rig extrinsics;
        ``cameras`` a Kannala-Brandt camera with batch (V,); ``images`` (T, V, 3, H, W) uint8 if
        asked; ``sequence``, ``action`` (str) and ``frames`` (T,) int64 frame indices.
    """

    def __init__(
        self,
        root: Path | str | DatasetReader,
        sequences: Sequence[str] | None = None,
        actions: Sequence[str] | Sequence[ActionKey] | None = None,
        window: int = 1,
        undersample: int = 1,
        stride: int = 1,
        joints: str | Sequence[str] | Sequence[int] = "mo2cap2",
        views: Sequence[str] = ("left", "right"),
        images: bool = False,
        image_size: tuple[int, int] | None = None,
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        joint_names: Sequence[str] | None = None,
        calib_size: tuple[int, int] | None = None,
        cache_size: int | None = None,
        image_cache_mb: float = 0.0,
        decoder: Decoder = "auto",
        cameras: bool = True,
    ) -> None:
        self.window = _pos_int("window", window)
        self.undersample = _pos_int("undersample", undersample)
        self.stride = _pos_int("stride", stride)
        if image_size is not None:
            if len(image_size) != 2 or any(not isinstance(s, int) or s <= 0 for s in image_size):
                raise ValueError(
                    f"image_size: expected (W, H) positive integers, got {image_size!r}"
                )
        self.views = tuple(layout.view_name(v) for v in views)
        if not self.views or any(v not in layout.VIEWS for v in self.views):
            raise ValueError(
                f"views: expected a non-empty subset of {layout.VIEWS}, got {tuple(views)}"
            )
        if isinstance(root, (str, Path)):
            self.reader: DatasetReader = FrameReader(
                root,
                self.views,
                image_size=calib_size,
                cache_size=64 if cache_size is None else cache_size,
                image_cache_mb=image_cache_mb,
            )
        elif isinstance(root, DatasetReader):
            if calib_size is not None or image_cache_mb:
                raise ValueError(
                    "calib_size, image_cache_mb: options of the FRAME-layout reader; pass them "
                    "to the reader given as root"
                )
            missing = [v for v in self.views if v not in root.views]
            if missing:
                raise ValueError(f"views: the reader serves {root.views}, not {missing}")
            self.reader = root
            if cache_size is not None:
                self.reader.cache_size = cache_size
        else:
            raise TypeError(
                "root: expected a dataset folder (str or Path) or a DatasetReader, got "
                f"{type(root).__name__}"
            )
        # the reader's images come in its view order; the dataset's views select from them
        self._view_index = [self.reader.views.index(v) for v in self.views]
        self.joints, self.joint_names = joints, joint_names
        self.images, self.image_size, self.transform = images, image_size, transform
        self.dtype, self.decoder, self.with_cameras = dtype, decoder, cameras
        self._prepared: OrderedDict[ActionKey, dict[str, Tensor]] = OrderedDict()
        self._cams: dict[str, Any] = {}

        all_seqs = self.reader.sequences()
        seqs = list(all_seqs) if sequences is None else list(sequences)
        unknown = [s for s in seqs if s not in all_seqs]
        if unknown:
            raise DatasetError(self.reader.root, f"unknown sequence(s) {unknown}")
        keys: list[ActionKey] = []
        pairs = None if actions is None else list(actions)
        for s in seqs:
            for a in self.reader.actions(s):
                if pairs is None or a in pairs or (s, a) in pairs:
                    keys.append((s, a))
        self.keys = keys
        if cache_size is None:
            self.reader.cache_size = max(len(keys), 1)
        counts = [
            num_windows(self.reader.n_frames(s, a), self.window, self.undersample, self.stride)
            for s, a in keys
        ]
        self.counts = np.asarray(counts, dtype=np.int64)
        self._ends = np.cumsum(self.counts)

    def __getstate__(self) -> dict[str, Any]:
        # workers start with empty caches (the reader drops its own)
        state = self.__dict__.copy()
        state["_prepared"], state["_cams"] = OrderedDict(), {}
        return state

    def __len__(self) -> int:
        return int(self._ends[-1]) if len(self._ends) else 0

    def locate(self, index: int) -> tuple[str, str, np.ndarray]:
        """``(sequence, action, frame indices (T,))`` of item ``index``."""
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"FrameDataset: index {index} out of range for {n} windows")
        index %= n
        k = int(np.searchsorted(self._ends, index, side="right"))
        i = index - (int(self._ends[k - 1]) if k else 0)
        frames = i * self.stride + self.undersample * np.arange(self.window)
        return self.keys[k][0], self.keys[k][1], frames

    # ------------------------------------------------------------------ cached per-action tensors
    def _prepare(self, sequence: str, action: str) -> dict[str, Tensor]:
        key = (sequence, action)
        hit = self._prepared.get(key)
        if hit is not None:
            self._prepared.move_to_end(key)
            return hit
        meta = self.reader.meta(sequence)
        a = self.reader.action(sequence, action)
        idx = resolve_joints(self.joints, meta, self.joint_names)
        # a copy: the reader's arrays are read-only (shared between readers, reader.shared_action)
        t = lambda x: torch.tensor(np.asarray(x), dtype=self.dtype)  # noqa: E731
        V = self.views
        rig = np.stack([meta.T_middle_cam[v] for v in V])
        gt_middle = a.poses.get(layout.MIDDLE)
        if (
            gt_middle is None
        ):  # the rig defines the middle frame: T_world_middle = T_world_left inv(T_middle_left)
            left = layout.VIEWS[0]
            gt_middle = a.poses[left].astype(np.float64) @ np.linalg.inv(
                meta.T_middle_cam[left].astype(np.float64)
            )
        out = {
            "joints_world": t(a.joints_3d[:, idx]),
            "joints_cam": t(np.stack([a.joints_cam[v][:, idx] for v in V], 1)),
            "joints_2d": t(np.stack([a.joints_2d[v][:, idx] for v in V], 1)),
            "masks": torch.from_numpy(np.stack([a.masks[v][:, idx] for v in V], 1).astype(bool)),
            "T_world_cam": t(np.stack([a.poses[v] for v in V], 1)),
            "T_world_middle": t(gt_middle),
            "T_world_cam_tracked": t(np.stack([a.on_device_poses[v] for v in V], 1)),
            "T_world_middle_tracked": t(a.on_device_poses[layout.MIDDLE]),
            "T_middle_cam": t(rig),
        }
        if self.image_size is not None:
            # each view's own calibrated size (the views of a rig may differ), pixel centres kept
            W, H = self.image_size
            sizes = [(meta.intrinsics[v].width, meta.intrinsics[v].height) for v in V]
            scale = torch.tensor([[W / w0, H / h0] for w0, h0 in sizes], dtype=self.dtype)
            out["joints_2d"] = (out["joints_2d"] + 0.5) * scale[:, None] - 0.5
        self._prepared[key] = out
        while len(self._prepared) > self.reader.cache_size:
            self._prepared.popitem(last=False)
        return out

    def cameras(self, sequence: str) -> Any:
        """The sequence's cameras, batch (V,), resized to ``image_size`` when given."""
        if sequence not in self._cams:
            cams = self.reader.meta(sequence).cameras(self.views, self.dtype)
            if self.image_size is not None:
                cams = cams.resized(*self.image_size)
            self._cams[sequence] = cams
        return self._cams[sequence]

    def _load_images(self, sequence: str, action: str, frames: np.ndarray) -> Tensor:
        frames_np = self.reader.images(sequence, action, frames, self.decoder)
        if self._view_index != list(range(frames_np.shape[1])):
            frames_np = frames_np[:, self._view_index]
        imgs = torch.from_numpy(np.ascontiguousarray(frames_np))  # (T, V, H, W, 3)
        imgs = imgs.permute(0, 1, 4, 2, 3)
        if self.image_size is not None and tuple(imgs.shape[-1:-3:-1]) != tuple(self.image_size):
            T, V = imgs.shape[:2]
            W, H = self.image_size
            x = imgs.reshape(T * V, *imgs.shape[2:]).float()
            x = torch.nn.functional.interpolate(
                x, size=(H, W), mode="bilinear", antialias=True, align_corners=False
            )
            imgs = x.round_().clamp_(0, 255).to(torch.uint8).reshape(T, V, 3, H, W)
        return imgs.contiguous()

    def __getitem__(self, index: int) -> dict[str, Any]:
        sequence, action, frames = self.locate(index)
        arrays = self._prepare(sequence, action)
        f = torch.from_numpy(frames)
        item: dict[str, Any] = {
            k: (v if k == "T_middle_cam" else v.index_select(0, f)) for k, v in arrays.items()
        }
        if self.with_cameras:
            item["cameras"] = self.cameras(sequence)
        if self.images:
            item["images"] = self._load_images(sequence, action, frames)
        item["sequence"], item["action"], item["frames"] = sequence, action, f
        return self.transform(item) if self.transform is not None else item


def collate(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Batches items: tensors stacked on a new dim 0, cameras with ``CameraModel.stack`` (batch
    (B, V)), strings and anything else gathered in lists."""
    if not items:
        raise ValueError("collate: expected at least one item")
    from egogeom.cameras.base import CameraModel

    out: dict[str, Any] = {}
    for key in items[0]:
        values = [it[key] for it in items]
        first = values[0]
        if isinstance(first, Tensor):
            out[key] = torch.stack(values, 0)
        elif isinstance(first, CameraModel):
            out[key] = type(first).stack(values, 0)
        else:
            out[key] = values
    return out


# ---------------------------------------------------------------------------------- splits
def _actor_key(actor: str | int, present: Collection[str]) -> str:
    """An actor id as named in the dataset: a number matches ``actor<digits>`` of that value
    whatever its zero padding (``3`` -> ``actor03``, or ``actor003`` past 100 actors)."""
    if not isinstance(actor, (int, np.integer)):
        return str(actor)
    for name in present:
        m = re.fullmatch(r"actor(\d+)", name)
        if m is not None and int(m.group(1)) == int(actor):
            return name
    return f"actor{int(actor):02d}"


def split_by_actor(
    root: Path | str, test_actors: Sequence[str | int]
) -> tuple[list[str], list[str]]:
    """``(train_sequences, test_sequences)``: every sequence of a test actor goes to test.

    Args:
        test_actors: actor ids (``"actor03"``, ``"test_actor00"``) or numbers (3 -> ``"actor03"``,
            or ``"actor003"`` in a dataset of more than 100 actors).
    """
    seqs = list_sequences(root)
    actors = {s: actor_of(s) for s in seqs}
    present = set(actors.values())
    wanted = {_actor_key(a, present) for a in test_actors}
    unknown = sorted(wanted - set(actors.values()))
    if unknown:
        raise ValueError(
            f"test_actors: {unknown} not in {Path(root)} (actors: {sorted(set(actors.values()))})"
        )
    test = [s for s in seqs if actors[s] in wanted]
    return [s for s in seqs if s not in test], test


def split_by_action(
    root: Path | str, test_actions: Sequence[str], sequences: Sequence[str] | None = None
) -> tuple[list[ActionKey], list[ActionKey]]:
    """``(train, test)`` lists of ``(sequence, action)``: the named actions go to test."""
    seqs = list_sequences(root) if sequences is None else list(sequences)
    pairs = [(s, a) for s in seqs for a in list_actions(root, s)]
    wanted = set(test_actions)
    unknown = sorted(wanted - {a for _, a in pairs})
    if unknown:
        raise ValueError(f"test_actions: {unknown} not found in {Path(root)}")
    return [p for p in pairs if p[1] not in wanted], [p for p in pairs if p[1] in wanted]


def folds_by_actor(
    root: Path | str, k: int, sequences: Sequence[str] | None = None
) -> list[list[str]]:
    """``k`` disjoint lists of sequences, each actor in exactly one fold (actors dealt round-robin
    in sorted order), for cross-training caching."""
    k = _pos_int("k", k)
    seqs = list_sequences(root) if sequences is None else list(sequences)
    actors = sorted({actor_of(s) for s in seqs})
    if k > len(actors):
        raise ValueError(f"k: {k} folds need at least {k} actors, got {len(actors)}")
    fold_of = {a: i % k for i, a in enumerate(actors)}
    folds: list[list[str]] = [[] for _ in range(k)]
    for s in seqs:
        folds[fold_of[actor_of(s)]].append(s)
    return folds
