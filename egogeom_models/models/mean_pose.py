"""Parameter-free mean-pose baselines: what a model gets without looking at the images.

A :class:`MeanPose` in frame ``X`` (``"L"``, ``"M"`` or ``"F"``, the frames of
:mod:`egogeom_models.models.refiner`) is fitted once on the training split: every stored frame
``n`` of the training actions contributes its ground-truth left-camera joints ``p_L(n)`` (J x 3,
``joints_cam`` of view 0) mapped into X by the *tracked* transform of that frame,

    mu_X = (1 / N) * sum_n T_X_L(n) p_L(n)                      (J, 3),

with ``T_X_L`` from :func:`egogeom.frames.T_frame_left`: the identity for L,
the rig's ``T_middle_cam[left]`` for M, and
``inv(floor_frame(T_world_middle_tracked)) @ T_world_middle_tracked @ T_middle_cam[left]`` for F.
For a test window it predicts that constant in X for the last frame ``t`` and maps it back to L
through the same tracked transform of ``t``:

    p_hat_L(t) = inv(T_X_L(t)) mu_X.

``mu_X`` is the constant in X with the least mean squared training error (rigid maps keep
distances, so it minimizes ``sum_n |p_L(n) - inv(T_X_L(n)) c|^2`` over ``c``). The predictions
are unchanged when every ``T_X_L`` is replaced by ``S @ T_X_L`` for one fixed rigid ``S`` (``mu``
becomes ``S mu``), so F's y offset and ``floor_height`` (translations of F along up) do not
matter, and F reduces to L when the tracked F sits at a fixed rigid offset from the camera.

Only ground truth of the *training* sequences enters the fit (as the targets of a learner);
prediction reads the tracked pose and the rig of the test frame, never its ground truth nor its
images, so the rows go through :func:`egogeom_models.training.evaluate` like any learner.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from torch import Tensor

from egogeom import frames, se3
from egogeom._checks import check_trailing
from egogeom.frames import RigFrame, T_frame_left, check_rig_frame
from egogeom.io import FrameDataset, layout, resolve_joints
from egogeom_models.base import LEFT, joints_loss, target_left_cam
from egogeom_models.models.in_frame import InFrameModel, tracked_rig
from egogeom_models.registry import register

__all__ = ["MeanPoseConfig", "MeanPose", "joints_in_frame"]


@dataclasses.dataclass(frozen=True)
class MeanPoseConfig:
    """Mean-pose settings.

    Attributes:
        frame: where the mean is taken and predicted: ``"L"``, ``"M"`` or ``"F"``.
        num_joints: J (15: the mo2cap2 evaluation joints).
        up, floor_height: define F (:func:`egogeom.frames.floor_frame`), as the learners' F.
    """

    frame: RigFrame = "L"
    num_joints: int = 15
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0


def joints_in_frame(
    frame: RigFrame,
    joints_left: Tensor,
    T_world_middle: Tensor,
    T_middle_left: Tensor,
    up: str = "y",
    floor_height: float = 0.0,
) -> Tensor:
    """``T_X_L @ joints_left``: left-camera joints expressed in the frame ``X``.

    Args:
        frame: ``"L"``, ``"M"`` or ``"F"``.
        joints_left: ``(..., J, 3)`` joints in the left camera frame L.
        T_world_middle: ``(..., 4, 4)`` tracked pose of M.
        T_middle_left: ``(..., 4, 4)`` the rig's ``T_middle_cam`` of the left camera.
        up, floor_height: define F.

    Returns:
        ``(..., J, 3)`` the joints in X (the dtype of ``T_world_middle``).
    """
    T_X_L, _ = T_frame_left(frame, T_world_middle, T_middle_left, up, floor_height)
    return se3.transform_points(T_X_L, joints_left.to(T_X_L.dtype))


def _frame_dataset(dataset: Any) -> FrameDataset:
    """The :class:`FrameDataset` of ``dataset`` (itself or its ``.frames``), checked: at least
    one action, view 0 the left camera."""
    ds = dataset if isinstance(dataset, FrameDataset) else getattr(dataset, "frames", None)
    if not isinstance(ds, FrameDataset):
        raise TypeError(
            f"MeanPose.fit: expected a FrameDataset (or a wrapper with .frames), "
            f"got {type(dataset).__name__}"
        )
    if not ds.keys:
        raise ValueError("MeanPose.fit: the training dataset has no action (empty split)")
    if ds.views[0] != layout.VIEWS[0]:
        raise ValueError(f"MeanPose.fit: view 0 must be the left camera, got {ds.views[0]!r}")
    return ds


def _finite(name: str, x: Tensor, where: str) -> None:
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name}: non-finite values in {where}")


@register(MeanPoseConfig, "mean_pose")
class MeanPose(InFrameModel):
    """The training mean of the joints in frame X, predicted for every frame (module docstring).

    Buffers (saved in the state dict): ``mean_frame (J, 3)`` float64, ``mu_X`` in metres;
    ``num_frames ()`` int64, the training frames averaged (0: not fitted). ``fitted_on`` lists
    the ``(sequence, action)`` pairs of the last :meth:`fit` (not saved).

    Outputs of ``forward``: ``joints_frame (B, J, 3)`` the mean in X, ``T_frame_L (B, 4, 4)``
    (float64).
    """

    inputs: ClassVar[frozenset[str]] = frozenset({"T_world_middle_tracked", "T_middle_cam"})

    mean_frame: Tensor
    num_frames: Tensor

    def __init__(self, config: MeanPoseConfig | None = None) -> None:
        super().__init__()
        cfg = config or MeanPoseConfig()
        check_rig_frame("frame", cfg.frame)
        if not isinstance(cfg.num_joints, int) or cfg.num_joints < 1:
            raise ValueError(f"num_joints: expected a positive integer, got {cfg.num_joints!r}")
        frames.resolve_up(cfg.up)
        if not math.isfinite(cfg.floor_height):
            raise ValueError(f"floor_height: expected a finite number, got {cfg.floor_height!r}")
        self.config = cfg
        self.register_buffer("mean_frame", torch.zeros(cfg.num_joints, 3, dtype=torch.float64))
        self.register_buffer("num_frames", torch.zeros((), dtype=torch.int64))
        self.fitted_on: tuple[tuple[str, str], ...] = ()

    # ------------------------------------------------------------------------------ fitting
    @classmethod
    def from_dataset(
        cls,
        dataset: Any,
        frame: RigFrame = "L",
        up: Literal["y", "z"] = "y",
        floor_height: float = 0.0,
    ) -> MeanPose:
        """A mean pose in ``frame`` with J from the dataset's joint selection, fitted on it
        (:meth:`fit`)."""
        ds = _frame_dataset(dataset)
        meta = ds.reader.meta(ds.keys[0][0])
        num_joints = len(resolve_joints(ds.joints, meta, ds.joint_names))
        return cls(MeanPoseConfig(frame, num_joints, up, floor_height)).fit(ds)

    @property
    def fitted(self) -> bool:
        """Whether a mean has been fitted (or loaded)."""
        return int(self.num_frames) > 0

    def fit_arrays(
        self,
        chunks: Iterable[tuple[Tensor | np.ndarray, Tensor | np.ndarray, Tensor | np.ndarray]],
    ) -> MeanPose:
        """Fits ``mu_X`` on chunks of training frames; returns ``self``.

        Args:
            chunks: ``(joints_left (N, J, 3), T_world_middle_tracked (N, 4, 4),
                T_middle_left (N, 4, 4) or (4, 4))`` per chunk (e.g. one action), any float
                dtype; summed in float64 in the given order (deterministic).

        Raises:
            ValueError: no frame at all, a shape that is not the above (J = ``num_joints``), or
                non-finite values.
        """
        cfg = self.config
        total = torch.zeros(cfg.num_joints, 3, dtype=torch.float64)
        n = 0
        for i, chunk in enumerate(chunks):
            joints, T_wm, T_ml = (torch.as_tensor(x).to(torch.float64) for x in chunk)
            if joints.ndim != 3 or joints.shape[1:] != (cfg.num_joints, 3):
                raise ValueError(
                    f"joints_left: expected shape (N, {cfg.num_joints}, 3) in chunk {i}, "
                    f"got {tuple(joints.shape)}"
                )
            N = joints.shape[0]
            check_trailing("T_world_middle_tracked", T_wm, (4, 4))
            if T_wm.shape != (N, 4, 4):
                raise ValueError(
                    f"T_world_middle_tracked: expected shape ({N}, 4, 4) in chunk {i}, "
                    f"got {tuple(T_wm.shape)}"
                )
            if T_ml.shape not in ((4, 4), (N, 4, 4)):
                raise ValueError(
                    f"T_middle_left: expected shape (4, 4) or ({N}, 4, 4) in chunk {i}, "
                    f"got {tuple(T_ml.shape)}"
                )
            for name, x in (
                ("joints_left", joints),
                ("T_world_middle_tracked", T_wm),
                ("T_middle_left", T_ml),
            ):
                _finite(name, x, f"chunk {i}")
            if N == 0:
                continue
            pts = joints_in_frame(
                cfg.frame, joints, T_wm, T_ml.expand(N, 4, 4), cfg.up, cfg.floor_height
            )
            total += pts.sum(0)
            n += N
        if n == 0:
            raise ValueError("MeanPose.fit: no training frame (the training set is empty)")
        with torch.no_grad():
            self.mean_frame.copy_((total / n).to(self.mean_frame))
            self.num_frames.fill_(n)
        return self

    def fit(self, dataset: Any) -> MeanPose:
        """Fits ``mu_X`` on **every stored frame** of the actions of a training dataset.

        Reads the reader's arrays (no images, no windows: the mean does not depend on the
        table's window or undersampling): per action the left view's ``joints_cam`` with the
        dataset's joint selection, the tracked middle pose and the rig.

        Args:
            dataset: a :class:`egogeom.io.FrameDataset` of the training sequences (view 0 the
                left camera), or a wrapper with one under ``.frames``
                (:class:`egogeom_models.data.CachedPredictions`).

        Returns:
            ``self``, with ``fitted_on`` the dataset's ``(sequence, action)`` pairs.

        Raises:
            TypeError: not such a dataset. ValueError: no action or frame, view 0 not the left
                camera, a joint count other than ``num_joints``, non-finite values.
        """
        ds = _frame_dataset(dataset)
        keys = list(ds.keys)
        left = ds.views[0]

        def chunks() -> Iterable[tuple[Tensor, Tensor, Tensor]]:
            for s, a in keys:
                meta = ds.reader.meta(s)
                arrays = ds.reader.action(s, a)
                idx = resolve_joints(ds.joints, meta, ds.joint_names)
                # copies: the reader's arrays are read-only (shared between readers)
                yield (
                    torch.tensor(arrays.joints_cam[left][:, idx]),
                    torch.tensor(arrays.on_device_poses[layout.MIDDLE]),
                    torch.tensor(meta.T_middle_cam[left]),
                )

        self.fit_arrays(chunks())
        self.fitted_on = tuple(keys)
        return self

    # ------------------------------------------------------------------------------ protocol
    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        if not self.fitted:
            raise RuntimeError("MeanPose: not fitted (call fit(train_dataset) first)")
        cfg = self.config
        dt, dev = self.mean_frame.dtype, self.mean_frame.device
        T_wm, T_mc = tracked_rig(batch, dt)
        if T_mc.ndim != 4 or T_mc.shape[0] != T_wm.shape[0]:
            raise ValueError(
                f"T_middle_cam: expected shape (B={T_wm.shape[0]}, V, 4, 4), "
                f"got {tuple(T_mc.shape)}"
            )
        T_wm = T_wm.to(dev)
        T_ml = T_mc[:, LEFT].to(dev)
        T_frame_L, _ = T_frame_left(cfg.frame, T_wm, T_ml, cfg.up, cfg.floor_height)
        B = T_wm.shape[0]
        joints = self.mean_frame.expand(B, cfg.num_joints, 3)
        return {"joints_frame": joints, "T_frame_L": T_frame_L}

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        """The squared error in L (equal to the one in X: rigid maps keep distances); nothing
        to train."""
        return joints_loss(self.predict_camera(batch, out), target_left_cam(batch), "mse")
