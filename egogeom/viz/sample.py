"""Draw one dataset sample: both fisheye views with the projected skeleton, and a 3D view.

The views show the stored ``joints2D``: **visible** joints (``masks`` true) as filled dots joined
by solid bones, occluded or out-of-view joints as hollow rings joined by dashed bones (left side
blue, right side red, spine green). The 3D view shows the world skeleton, the floor (y = 0) as a
grid, and the frames L, R (GT camera poses), M (``egocam_middle``) and F (the floor frame of M,
:func:`egogeom.frames.floor_frame`) as axis triads, x red, y green, z blue. The world is y up;
the plot's vertical axis is the world's y (plot axes: x, -z, y, a proper rotation, so nothing is
mirrored).

matplotlib is an optional extra (``pip install -e ".[viz]"``), imported when drawing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from egogeom.io import layout

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D

__all__ = ["body_bones", "draw_view", "draw_scene_3d", "draw_sample", "world_to_plot"]

# finger joints and hand ends: the synthetic humanoid has no hands to draw them on
_FINGERS = ("Thumb", "Index", "Middle", "Ring", "Pinky", "Hand_end")
_SIDE_COLOUR = {"Left": "#1f6fd6", "Right": "#d62728", "": "#2ca02c"}
_AXIS_COLOUR = ("#e41a1c", "#4daf4a", "#377eb8")  # x, y, z
# world (x, y, z), y up -> plot (X, Y, Z), Z up: X = x, Y = -z, Z = y (det +1: no mirror)
_TO_PLOT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError('egogeom.viz needs matplotlib: pip install -e ".[viz]"') from err
    return plt


def world_to_plot(points: np.ndarray) -> np.ndarray:
    """``(..., 3)`` y-up world points -> z-up plot coordinates (x, -z, y)."""
    return np.asarray(points, dtype=np.float64) @ _TO_PLOT.T


def _side(name: str) -> str:
    return "Left" if name.startswith("Left") else "Right" if name.startswith("Right") else ""


def body_bones(names: Sequence[str], parents: Sequence[int]) -> list[tuple[int, int]]:
    """``(child, parent)`` index pairs of a skeleton's bones without the finger and hand-end
    joints."""
    keep = [not any(f in n for f in _FINGERS) for n in names]
    return [(j, int(p)) for j, p in enumerate(parents) if p >= 0 and keep[j] and keep[int(p)]]


def draw_view(
    ax: Axes,
    image: np.ndarray | None,
    uv: np.ndarray,
    visible: np.ndarray,
    names: Sequence[str],
    parents: Sequence[int],
    title: str = "",
    size: tuple[int, int] | None = None,
    in_view: np.ndarray | None = None,
) -> None:
    """One camera view: ``image (H, W, 3)`` uint8 (or None), joints ``uv (J, 2)`` in pixels
    (OpenCV convention) with ``visible (J,)``; bones from ``parents (J,)``. ``in_view (J,)``:
    joints the lens sees (default: all); others (behind the camera) are not drawn."""
    uv = np.asarray(uv, dtype=np.float64)
    visible = np.asarray(visible).astype(bool)
    seen = np.ones(len(uv), dtype=bool) if in_view is None else np.asarray(in_view).astype(bool)
    if image is not None:
        H, W = image.shape[:2]
        ax.imshow(image, extent=(-0.5, W - 0.5, H - 0.5, -0.5), interpolation="nearest")
    else:
        W, H = size if size is not None else (int(uv[:, 0].max()) + 1, int(uv[:, 1].max()) + 1)
    inside = (
        np.isfinite(uv).all(-1)
        & (uv[:, 0] > -0.5)
        & (uv[:, 0] < W - 0.5)
        & (uv[:, 1] > -0.5)
        & (uv[:, 1] < H - 0.5)
    )
    inside &= seen | visible
    lw, ms = max(0.8, W / 160), max(2.5, W / 40)
    for j, p in body_bones(names, parents):
        if not (inside[j] and inside[p]):
            continue
        both = visible[j] and visible[p]
        ax.plot(
            uv[[j, p], 0],
            uv[[j, p], 1],
            color=_SIDE_COLOUR[_side(names[j])],
            lw=lw,
            ls="-" if both else (0, (2, 2)),
            alpha=0.95 if both else 0.7,
        )
    drawn = [j for j in range(len(names)) if inside[j] and not any(f in names[j] for f in _FINGERS)]
    for j in drawn:
        c = _SIDE_COLOUR[_side(names[j])]
        if visible[j]:
            ax.plot(uv[j, 0], uv[j, 1], "o", ms=ms, mfc=c, mec="white", mew=0.6)
        else:
            ax.plot(uv[j, 0], uv[j, 1], "o", ms=ms, mfc="none", mec=c, mew=1.0)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def _triad(ax: Axes3D, T: np.ndarray, label: str, length: float, away: np.ndarray) -> None:
    """Axis triad of ``T (4, 4)``; the label sits ``away`` (world direction) from the origin so
    that labels of nearby frames (L, M, R are centimetres apart) do not overlap."""
    o = world_to_plot(T[:3, 3])
    for k in range(3):
        tip = world_to_plot(T[:3, 3] + length * T[:3, k])
        ax.plot([o[0], tip[0]], [o[1], tip[1]], [o[2], tip[2]], color=_AXIS_COLOUR[k], lw=1.6)
    t = world_to_plot(T[:3, 3] + 1.3 * length * away)
    ax.text(t[0], t[1], t[2], label, fontsize=8, color="black", ha="center", va="center")


def draw_scene_3d(
    ax: Axes3D,
    joints_world: np.ndarray,
    names: Sequence[str],
    parents: Sequence[int],
    frames: Mapping[str, np.ndarray],
    *,
    floor_height: float = 0.0,
    triad_length: float = 0.12,
    title: str = "",
) -> None:
    """3D view (``ax`` from ``projection="3d"``): skeleton ``joints_world (J, 3)`` (y up), the
    floor plane as a grid, and each ``frames[label] (4, 4)`` ``T_world_frame`` as an axis triad."""
    p = world_to_plot(joints_world)
    for j, q in body_bones(names, parents):
        ax.plot(
            p[[j, q], 0], p[[j, q], 1], p[[j, q], 2], color=_SIDE_COLOUR[_side(names[j])], lw=2.0
        )
    body = [j for j in range(len(names)) if not any(f in names[j] for f in _FINGERS)]
    ax.scatter(p[body, 0], p[body, 1], p[body, 2], s=6, color="black", depthshade=False)
    origins = (
        np.stack([np.asarray(T)[:3, 3] for T in frames.values()]) if frames else np.zeros((0, 3))
    )
    pts = np.concatenate([np.asarray(joints_world, dtype=np.float64)[body], origins])
    lo, hi = pts.min(0), pts.max(0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) + 0.25
    # floor grid around the body (world x, z at y = floor_height)
    g = np.linspace(-half, half, 9)
    for a in g:
        for line in (
            np.stack(
                [centre[0] + np.full_like(g, a), np.full_like(g, floor_height), centre[2] + g], -1
            ),
            np.stack(
                [centre[0] + g, np.full_like(g, floor_height), centre[2] + np.full_like(g, a)], -1
            ),
        ):
            pl = world_to_plot(line)
            ax.plot(pl[:, 0], pl[:, 1], pl[:, 2], color="0.75", lw=0.6)
    mean = origins.mean(0) if len(origins) else np.zeros(3)
    for label, T in frames.items():
        T = np.asarray(T, dtype=np.float64)
        d = T[:3, 3] - mean
        d[1] = 0.0  # spread labels horizontally; a frame at the mean gets its label above
        n = float(np.linalg.norm(d))
        away = d / n if n > 1e-3 else np.array([0.0, 1.0, 0.0])
        if T[1, 3] < floor_height + 0.05:  # on the floor (F): label below the floor line
            away = np.array([0.0, -0.5, 0.0]) + 0.5 * away
        _triad(ax, T, label, triad_length, away)
    c = world_to_plot(np.array([centre[0], floor_height + half, centre[2]]))
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(floor_height, floor_height + 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)", fontsize=7, labelpad=-8)
    ax.set_ylabel("-z (m)", fontsize=7, labelpad=-8)
    ax.set_zlabel("y, up (m)", fontsize=7, labelpad=-8)
    ax.tick_params(labelsize=6, pad=-3)
    ax.view_init(elev=18.0, azim=-60.0)
    if title:
        ax.set_title(title, fontsize=9)


def _in_view(
    camera: Any, points_cam: np.ndarray, uv: np.ndarray, max_angle_deg: float = 100.0
) -> np.ndarray:
    """(J,) joints the camera model projects validly, within ``max_angle_deg`` of its axis, to
    (within 1 px) the stored ``uv (J, 2)`` (datasets store placeholders for unseen joints)."""
    import torch

    p = torch.tensor(np.asarray(points_cam, dtype=np.float64))  # a copy: may be read-only
    proj, valid = camera.project(p)
    angle = torch.rad2deg(torch.atan2(p[..., :2].norm(dim=-1), p[..., 2]))
    close = np.linalg.norm(proj.numpy() - np.asarray(uv, dtype=np.float64), axis=-1) < 1.0
    return (valid & (angle <= max_angle_deg)).numpy() & close


def draw_sample(
    root: Path | str,
    sequence: str | None = None,
    action: str | None = None,
    frame: int = 0,
    *,
    out: Path | str | None = None,
    images: bool = True,
    dpi: int = 130,
) -> Figure:
    """Draws frame ``frame`` of an action of a FRAME-layout dataset (see the module docstring).

    ``sequence`` / ``action`` default to the first ones found. Saves to ``out`` when given.
    """
    import torch

    from egogeom.frames import floor_frame
    from egogeom.io.files import DatasetError
    from egogeom.io.reader import FrameReader
    from egogeom.skeleton import FRAME69

    plt = _pyplot()
    reader = FrameReader(root)
    if sequence is None:
        seqs = reader.sequences()
        if not seqs:
            raise DatasetError(Path(root), "no sequences found")
        sequence = seqs[0]
    if action is None:
        acts = reader.actions(sequence)
        if not acts:
            raise DatasetError(layout.actions_dir(root, sequence), "no actions found")
        action = acts[0]
    meta = reader.meta(sequence)
    arrays = reader.action(sequence, action)
    if not 0 <= frame < arrays.n_frames:
        raise ValueError(
            f"frame: expected 0 <= frame < {arrays.n_frames} ({sequence}/{action}), got {frame}"
        )
    if meta.joint_names is not None:
        names = meta.joint_names
        parents = list(meta.joint_set().parents)
    else:
        names, parents = FRAME69.names, list(FRAME69.parents)
    imgs = reader.images(sequence, action, [frame])[0] if images else [None] * len(layout.VIEWS)
    cams = {v: meta.intrinsics[v].camera(torch.float64) for v in layout.VIEWS}

    fig = plt.figure(figsize=(11.0, 3.9), dpi=dpi)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.0, 1.25), wspace=0.04)
    for k, v in enumerate(layout.VIEWS):
        intr = meta.intrinsics[v]
        n_vis = int(np.asarray(arrays.masks[v][frame]).astype(bool).sum())
        draw_view(
            fig.add_subplot(grid[0, k]),
            imgs[k],
            arrays.joints_2d[v][frame],
            arrays.masks[v][frame],
            names,
            parents,
            title=f"{v} ({n_vis} joints visible)",
            size=(intr.width, intr.height),
            in_view=_in_view(cams[v], arrays.joints_cam[v][frame], arrays.joints_2d[v][frame]),
        )
    poses = arrays.poses
    T_mid = poses.get(layout.MIDDLE)
    if (
        T_mid is None
    ):  # the GT middle pose is optional in the layout: derive it from the left camera
        T_mid = poses[layout.VIEWS[0]] @ np.linalg.inv(meta.T_middle_cam[layout.VIEWS[0]])
    T_mid_f = T_mid[frame].astype(np.float64)
    T_floor = floor_frame(torch.from_numpy(T_mid_f)).numpy()
    frames3d = {
        "L": poses[layout.VIEWS[0]][frame],
        "R": poses[layout.VIEWS[1]][frame],
        "M": T_mid_f,
        "F": T_floor,
    }
    draw_scene_3d(
        fig.add_subplot(grid[0, 2], projection="3d"),
        arrays.joints_3d[frame],
        names,
        parents,
        frames3d,
        title="world (y up): skeleton, floor, L R M F",
    )
    fig.suptitle(f"{sequence} / {action} / frame {frame}", fontsize=10, y=0.99)
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, bbox_inches="tight")
    return fig
