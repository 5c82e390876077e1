"""``egogeom check PATH``: validate a FRAME-layout dataset folder and name every problem.

Checks, per sequence and action: every file present and readable; npz keys, shapes and dtypes
consistent with ``n_frames.txt`` and the skeleton; values finite; rotations rigid; the GT middle
pose consistent with the left camera and the rig; ``joints3D_cc == inv(T_world_cam) @
joints_3D``; ``joints2D`` equal to the projection of ``joints_3D`` through the GT camera pose and
the intrinsics wherever ``masks`` marks a joint visible (max pixel error reported per action);
JPEG frames present for every frame, complete (end-of-image marker) and decodable, of one size,
matching the intrinsics' image size.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from egogeom.io import layout
from egogeom.io.files import DatasetError, decode_jpeg, jpeg_complete, jpeg_size
from egogeom.io.meta import (
    SequenceMeta,
    list_actions,
    list_sequences,
    read_sequence_meta,
    stored_views,
)
from egogeom.io.reader import ActionArrays, read_action
from egogeom.io.validate import mask_problems, real_problems, rigid_problems

__all__ = ["Problem", "ActionStats", "CheckReport", "check_dataset", "add_arguments", "run", "HELP"]

HELP = (
    "validate a FRAME-layout dataset folder (files, shapes, rigid poses, 2D/3D joint consistency)"
)


@dataclass(frozen=True)
class Problem:
    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True)
class ActionStats:
    sequence: str
    action: str
    n_frames: int
    max_px_error: float  # over visible joints and both views (nan when none visible)
    max_cc_error: float  # metres, joints3D_cc vs inv(T_world_cam) @ joints_3D
    n_visible: int


@dataclass
class CheckReport:
    root: Path
    problems: list[Problem] = field(default_factory=list)
    actions: list[ActionStats] = field(default_factory=list)
    n_sequences: int = 0

    @property
    def ok(self) -> bool:
        return not self.problems

    def add(self, path: Path, message: str) -> None:
        self.problems.append(Problem(Path(path), message))


def _check_values(report: CheckReport, path: Path, problems: list[str]) -> bool:
    for m in problems:
        report.add(path, m)
    return not problems


def _check_finite(report: CheckReport, path: Path, name: str, arr: np.ndarray) -> bool:
    return _check_values(report, path, real_problems(name, arr))


def _check_meta(report: CheckReport, meta: SequenceMeta, rigid_tol: float) -> None:
    for v, T in meta.T_middle_cam.items():
        path = meta.folder / "meta" / "transforms" / f"{v}_to_{layout.MIDDLE}.npz"
        _check_values(report, path, rigid_problems("transform", T, rigid_tol))


def _check_action(
    report: CheckReport,
    root: Path,
    meta: SequenceMeta,
    a: ActionArrays,
    views: tuple[str, ...],
    *,
    px_tol: float,
    cc_tol: float,
    rigid_tol: float,
    images: bool,
    decode: bool,
) -> None:
    import torch

    folder = layout.action_dir(root, a.sequence, a.action)
    J = a.joints_3d.shape[1]
    jpath = layout.joints_3d_path(folder)
    if J != meta.n_joints:
        report.add(jpath, f"{J} joints but index_tree.json lists {meta.n_joints}")
    finite = _check_finite(report, jpath, "translations", a.joints_3d)
    gt_ok = {}  # GT camera poses usable for the joint checks
    for table, path_of in (
        (a.poses, layout.pose_path),
        (a.on_device_poses, layout.on_device_pose_path),
    ):
        for cam, T in table.items():
            path = path_of(folder, cam)
            ok = _check_values(report, path, rigid_problems("pose", T, rigid_tol))
            if table is a.poses:
                gt_ok[cam] = ok
    if layout.MIDDLE in a.poses and views[0] == layout.VIEWS[0]:
        left = layout.VIEWS[0]
        pred = a.poses[layout.MIDDLE].astype(np.float64) @ meta.T_middle_cam[left].astype(
            np.float64
        )
        gap = float(np.abs(pred - a.poses[left]).max(initial=0.0))
        if gap > max(cc_tol, 1e-5):
            report.add(
                layout.pose_path(folder, layout.MIDDLE),
                f"T_world_middle @ T_middle_left differs from T_world_left by {gap:.2e} "
                "(rig inconsistent)",
            )

    max_px, max_cc, n_vis = 0.0, 0.0, 0
    for v in views:
        vpath = layout.joints_view_path(folder, v)
        ok = all(
            [
                _check_finite(report, vpath, "joints2D", a.joints_2d[v]),
                _check_finite(report, vpath, "joints3D_cc", a.joints_cam[v]),
                _check_values(report, vpath, mask_problems("masks", a.masks[v])),
            ]
        )
        if not (ok and finite and gt_ok.get(v, False)):
            continue
        T = a.poses[v].astype(np.float64)
        # joints in the camera: inv(T_world_cam) @ p = R^T (p - t)
        R, t = T[:, None, :3, :3], T[:, None, :3, 3]
        pc = np.einsum("nkji,nkj->nki", R, a.joints_3d.astype(np.float64) - t)
        cc_err = float(np.abs(pc - a.joints_cam[v]).max(initial=0.0))
        max_cc = max(max_cc, cc_err)
        if cc_err > cc_tol:
            report.add(
                vpath,
                f"joints3D_cc differs from inv(T_world_cam) @ joints_3D by {cc_err:.2e} m "
                f"(tolerance {cc_tol:g})",
            )
        try:
            cam = meta.intrinsics[v].camera(torch.float64)
        except ImportError as err:  # pragma: no cover - the camera module ships with egogeom
            report.add(
                layout.intrinsics_path(root, a.sequence, v), f"cannot build the camera ({err})"
            )
            continue
        uv, valid = cam.project(torch.from_numpy(pc))
        uv, valid = uv.numpy(), valid.numpy()
        vis = np.asarray(a.masks[v]).astype(bool)
        bad_model = vis & ~valid
        if bad_model.any():
            report.add(
                vpath,
                f"{int(bad_model.sum())} visible joints lie outside the camera model's "
                "field of view",
            )
        sel = vis & valid
        n_vis += int(sel.sum())
        if sel.any():
            e = np.linalg.norm(uv - a.joints_2d[v].astype(np.float64), axis=-1)[sel]
            px_err = float(e.max())
            max_px = max(max_px, px_err)
            if px_err > px_tol:
                worst = np.argwhere(sel)[int(np.argmax(e))]
                report.add(
                    vpath,
                    f"joints2D differs from the projection of joints_3D by up to {px_err:.3g} px "
                    f"(frame {worst[0]}, joint {worst[1]}; tolerance {px_tol:g} px)",
                )
    report.actions.append(
        ActionStats(
            a.sequence, a.action, a.n_frames, max_px if n_vis else float("nan"), max_cc, n_vis
        )
    )
    if images:
        _check_images(report, folder, meta, a.n_frames, views, decode)


def _check_unstored_views(
    report: CheckReport, root: Path, seq: str, views: tuple[str, ...]
) -> None:
    """A view without intrinsics whose data the actions hold: a lost calibration, not a
    one-camera recording."""
    try:
        actions = list_actions(root, seq)
    except DatasetError:
        return  # reported with the actions
    for v in layout.VIEWS:
        folders = (layout.action_dir(root, seq, a) for a in actions)
        if v not in views and any(
            layout.video_dir(f, v).exists() or layout.joints_view_path(f, v).exists()
            for f in folders
        ):
            report.add(
                layout.intrinsics_path(root, seq, v), "missing file (the actions hold this view)"
            )


def _check_images(
    report: CheckReport,
    folder: Path,
    meta: SequenceMeta,
    n: int,
    views: tuple[str, ...],
    decode: bool,
) -> None:
    for v in views:
        vdir = layout.video_dir(folder, v)
        if not vdir.is_dir():
            report.add(vdir, "missing folder")
            continue
        sizes: dict[tuple[int, int], int] = {}
        missing = []
        for i in range(n):
            p = layout.frame_path(folder, v, i)
            if not p.is_file():
                missing.append(p)
                continue
            try:
                s = jpeg_size(p)
                sizes[s] = sizes.get(s, 0) + 1
                if not jpeg_complete(p):  # the header reads fine on a file cut short
                    report.add(p, "JPEG cut short (no end-of-image marker)")
                elif decode:
                    decode_jpeg(p)
            except DatasetError as err:
                report.add(err.path, err.detail)
        for p in missing[:5]:
            report.add(p, "missing file")
        if len(missing) > 5:
            report.add(vdir, f"{len(missing)} of {n} frames missing in total")
        extra = sum(1 for p in vdir.glob(f"frame_*{layout.JPEG_SUFFIX}")) - (n - len(missing))
        if extra > 0:
            report.add(vdir, f"{extra} frames beyond n_frames.txt = {n}")
        if len(sizes) > 1:
            report.add(vdir, f"frames differ in size: {sorted(sizes)}")
        intr = meta.intrinsics[v]
        for s in sizes:
            if s != (intr.width, intr.height):
                report.add(
                    vdir,
                    f"frames are {s[0]}x{s[1]} but the intrinsics are for "
                    f"{intr.width}x{intr.height}",
                )


def check_dataset(
    path: Path | str,
    *,
    px_tol: float = 1e-3,
    cc_tol: float = 1e-5,
    rigid_tol: float = 1e-4,
    images: bool = True,
    decode: bool = True,
    views: tuple[str, ...] | None = None,
    image_size: tuple[int, int] | None = None,
) -> CheckReport:
    """Validates a dataset folder (or one sequence folder) and collects every problem found.

    Args:
        px_tol: largest allowed 2D joint error in pixels (1e-3 for synthetic data; real data needs
            a few pixels).
        cc_tol: largest allowed error of ``joints3D_cc`` in metres.
        rigid_tol: largest allowed ``|R^T R - I|`` entry.
        images: also check the JPEG frames (present, complete, of the intrinsics' size).
        decode: also decode every frame in full (what a training reader does); ``False`` keeps
            the cheap checks of header and end-of-image marker.
        views: the views to check; ``None``: each sequence's stored views (both, or the left
            one of a one-camera recording), with files of any other view reported.
        image_size: ``(W, H)`` of the images when neither the JSON nor a JPEG says it.
    """
    for name, tol in (("px_tol", px_tol), ("cc_tol", cc_tol), ("rigid_tol", rigid_tol)):
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
            raise ValueError(f"{name}: expected a finite tolerance >= 0, got {tol!r}")
    path = Path(path)
    root, only = path, None
    if (path / "meta").is_dir() or (path / "actions").is_dir():  # a single sequence folder
        root, only = path.parent, [path.name]
    report = CheckReport(root=path)
    try:
        seqs = only or list_sequences(root)
    except DatasetError as err:
        report.add(err.path, err.detail)
        return report
    if not seqs:
        report.add(root, "no sequence folders (expected root/<sequence>/meta and actions)")
    asked = None if views is None else tuple(layout.view_name(v) for v in views)
    for s in seqs:
        report.n_sequences += 1
        views = asked or stored_views(root, s)
        if asked is None:
            _check_unstored_views(report, root, s, views)
        try:
            meta = read_sequence_meta(root, s, views, image_size, strict=False)
        except DatasetError as err:
            report.add(err.path, err.detail)
            continue
        _check_meta(report, meta, rigid_tol)
        try:
            actions = list_actions(root, s)
        except DatasetError as err:
            report.add(err.path, "missing folder")
            continue
        if not actions:
            report.add(layout.actions_dir(root, s), "no actions")
        for act in actions:
            try:
                arrays = read_action(root, s, act, views, strict=False)
            except DatasetError as err:
                report.add(err.path, err.detail)
                continue
            _check_action(
                report,
                root,
                meta,
                arrays,
                views,
                px_tol=px_tol,
                cc_tol=cc_tol,
                rigid_tol=rigid_tol,
                images=images,
                decode=decode,
            )
    return report


# ---------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "path", type=Path, help="dataset root (root/<sequence>/...) or one sequence folder"
    )
    parser.add_argument(
        "--px-tol",
        type=float,
        default=1e-3,
        help="max 2D joint error in pixels (default 1e-3; real data: a few px)",
    )
    parser.add_argument(
        "--cc-tol", type=float, default=1e-5, help="max joints3D_cc error in metres (default 1e-5)"
    )
    parser.add_argument(
        "--rigid-tol", type=float, default=1e-4, help="max |R^T R - I| entry (default 1e-4)"
    )
    parser.add_argument("--no-images", action="store_true", help="skip the JPEG checks")
    parser.add_argument(
        "--no-decode",
        action="store_true",
        help="check JPEG headers and end markers only, without decoding every frame",
    )
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        help="image size when neither JSON nor JPEG gives it",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="print problems only")


def run(args: argparse.Namespace) -> int:
    report = check_dataset(
        args.path,
        px_tol=args.px_tol,
        cc_tol=args.cc_tol,
        rigid_tol=args.rigid_tol,
        images=not args.no_images,
        decode=not args.no_decode,
        image_size=tuple(args.image_size) if args.image_size else None,
    )
    if not args.quiet:
        for st in report.actions:
            print(
                f"{st.sequence}/{st.action}: {st.n_frames} frames, "
                f"max 2D error {st.max_px_error:.3g} px "
                f"over {st.n_visible} visible joints, max joints3D_cc error {st.max_cc_error:.2e} m"
            )
    for p in report.problems:
        print(f"PROBLEM {p}")
    n_frames = sum(st.n_frames for st in report.actions)
    summary = f"{report.n_sequences} sequences, {len(report.actions)} actions, {n_frames} frames"
    if report.ok:
        print(f"OK: {summary}, no problems")
        return 0
    print(f"FAILED: {summary}, {len(report.problems)} problem(s)")
    return 1
