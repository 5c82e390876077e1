"""Draws docs/figures/frames.png: the rig frames L, R, M and the floor frame F.

Run: ``.venv/bin/python docs/figures/draw_frames.py`` (matplotlib). Every frame in the figure is
computed by ``egogeom.frames`` from a head pose, so the picture shows what the code does.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from egogeom import frames, se3  # noqa: E402

OUT = Path(__file__).with_name("frames.png")
COLORS = ("#c0392b", "#27ae60", "#2e4a9e")  # x red, y green, z blue
HEAD_RADIUS = 0.1
VIEW = dict(elev=16, azim=-15)


def rot(axis, deg: float) -> torch.Tensor:
    v = torch.tensor(axis, dtype=torch.float64) * math.radians(deg)
    return se3.exp_so3(v)


def to_display(p: np.ndarray) -> np.ndarray:
    """World (y up) -> matplotlib axes (z up): (x, y, z) -> (x, -z, y), a proper rotation."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1)


def seg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The (x, y, z) coordinate rows of the segment a-b, for ``ax.plot(*seg(a, b))``."""
    return np.stack([a, b], 1)


def draw_triad(
    ax, T: torch.Tensor, name: str, length: float, label_offset=(0.0, 0.0, 0.0), lw: float = 2.5
) -> None:
    o = T[:3, 3].numpy()
    for i in range(3):
        tip = o + length * T[:3, i].numpy()
        a, b = to_display(o), to_display(tip)
        ax.plot(*seg(a, b), color=COLORS[i], lw=lw, solid_capstyle="round")
        ax.text(
            *to_display(o + 1.12 * length * T[:3, i].numpy()), "xyz"[i], color=COLORS[i], fontsize=8
        )
    ax.text(
        *to_display(o + np.asarray(label_offset)), name, fontsize=13, fontweight="bold", ha="center"
    )


def stick_body() -> tuple[dict[str, np.ndarray], list[tuple[str, str]]]:
    """A standing person facing +z (world), feet on the floor y = 0."""
    j = {
        "pelvis": (0.0, 0.95, 0.0), "neck": (0.0, 1.45, 0.02), "head": (0.0, 1.58, 0.04),
        "l_sh": (0.18, 1.42, 0.0), "r_sh": (-0.18, 1.42, 0.0), "l_el": (0.24, 1.15, 0.05),
        "r_el": (-0.24, 1.15, 0.05), "l_wr": (0.2, 0.92, 0.18), "r_wr": (-0.2, 0.92, 0.18),
        "l_hip": (0.1, 0.92, 0.0), "r_hip": (-0.1, 0.92, 0.0), "l_kn": (0.11, 0.5, 0.05),
        "r_kn": (-0.11, 0.5, 0.05), "l_an": (0.12, 0.08, 0.0), "r_an": (-0.12, 0.08, 0.0),
        "l_toe": (0.13, 0.02, 0.14), "r_toe": (-0.13, 0.02, 0.14),
    }  # fmt: skip
    bones = [
        ("pelvis", "neck"), ("neck", "head"), ("neck", "l_sh"), ("neck", "r_sh"), ("l_sh", "l_el"),
        ("r_sh", "r_el"), ("l_el", "l_wr"), ("r_el", "r_wr"), ("pelvis", "l_hip"),
        ("pelvis", "r_hip"),
        ("l_hip", "l_kn"), ("r_hip", "r_kn"), ("l_kn", "l_an"), ("r_kn", "r_an"), ("l_an", "l_toe"),
        ("r_an", "r_toe"),
    ]  # fmt: skip
    return {k: np.asarray(v) for k, v in j.items()}, bones


def scene() -> dict[str, torch.Tensor]:
    """Head pitched 25 deg down and yawed 20 deg; M in front of the face; cameras 6 cm either side
    of M, toed out 15 deg."""
    level = torch.stack(
        [torch.tensor(v, dtype=torch.float64) for v in ([0, 0, 1], [-1, 0, 0], [0, -1, 0])], -1
    )  # x_M forward, y_M to the wearer's right (world -x), z_M down at the body
    R_M = rot([0, 1, 0], 20.0) @ rot([1, 0, 0], 25.0) @ level
    in_front = rot([0, 1, 0], 20.0) @ torch.tensor([0.0, 0.04, 0.16], dtype=torch.float64)
    head = torch.tensor([0.0, 1.58, 0.04], dtype=torch.float64)
    T_world_device = se3.from_Rt(R_M, head + in_front)
    T_device_left = se3.from_Rt(
        rot([1, 0, 0], 15.0), torch.tensor([0.0, -0.06, 0.0], dtype=torch.float64)
    )
    T_device_right = se3.from_Rt(
        rot([1, 0, 0], -15.0), torch.tensor([0.0, 0.06, 0.0], dtype=torch.float64)
    )
    rig = frames.EgoRig(T_device_left, T_device_right)
    left, right = rig.camera_poses(T_world_device)
    return {
        "L": left, "R": right,
        "M": rig.T_world_middle(T_world_device), "F": rig.T_world_floor(T_world_device),
    }  # fmt: skip


def draw_head(ax, centre: np.ndarray, radius: float) -> None:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    pts = centre + radius * np.stack([np.cos(u) * np.sin(v), np.cos(v), np.sin(u) * np.sin(v)], -1)
    d = to_display(pts)
    ax.plot_surface(
        d[..., 0], d[..., 1], d[..., 2], color="#f1c27d", alpha=0.25, linewidth=0, shade=True
    )


def draw_floor(ax, centre: np.ndarray, half: float, step: float) -> None:
    ticks = np.arange(-half, half + 1e-9, step)
    for s in ticks:
        for a, b in (((s, 0, -half), (s, 0, half)), ((-half, 0, s), (half, 0, s))):
            pa, pb = to_display(centre + np.asarray(a)), to_display(centre + np.asarray(b))
            ax.plot(*seg(pa, pb), color="0.82", lw=0.6)


def setup(ax, centre: np.ndarray, radius: float, elev: float, azim: float, title: str) -> None:
    c = to_display(centre)
    ax.set_xlim(c[0] - radius, c[0] + radius)
    ax.set_ylim(c[1] - radius, c[1] + radius)
    ax.set_zlim(c[2] - radius, c[2] + radius)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    ax.set_title(title, fontsize=12)


def main() -> None:
    T = scene()
    joints, bones = stick_body()
    fig = plt.figure(figsize=(13, 6.5))

    # Left: the whole scene, M above F.
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    draw_floor(ax, np.array([0.0, 0.0, 0.2]), 0.8, 0.2)
    for a, b in bones:
        ax.plot(*seg(to_display(joints[a]), to_display(joints[b])), color="0.35", lw=3)
    draw_head(ax, joints["head"], HEAD_RADIUS)
    o_m, o_f = T["M"][:3, 3].numpy(), T["F"][:3, 3].numpy()
    ax.plot(*seg(to_display(o_m), to_display(o_f)), ls="--", color="0.3", lw=1.2)
    draw_triad(ax, T["M"], "M", 0.28, (0.0, 0.12, 0.0))
    draw_triad(ax, T["F"], "F", 0.4, (0.0, -0.1, 0.0))
    # The horizontal heading of x_M, drawn on the floor: it is z_F.
    x_m = T["M"][:3, 0].numpy()
    h = x_m - x_m[1] * np.array([0.0, 1.0, 0.0])
    h = h / np.linalg.norm(h)
    ax.plot(*seg(to_display(o_f), to_display(o_f + 0.55 * h)), color=COLORS[2], lw=1, ls=":")
    ax.text(
        *to_display(o_f + 0.62 * h + np.array([0.0, 0.04, 0.0])),
        "heading of $x_M$",
        fontsize=9,
        color=COLORS[2],
    )
    setup(
        ax,
        np.array([0.0, 0.85, 0.15]),
        0.9,
        VIEW["elev"],
        VIEW["azim"],
        "Floor frame F: M dropped onto the floor, $y_F$ = up",
    )

    # Right: close-up of the rig, the two cameras and their middle frame.
    ax = fig.add_subplot(1, 2, 2, projection="3d", computed_zorder=False)  # rig drawn over the head
    centre = T["M"][:3, 3].numpy()
    draw_head(ax, joints["head"], HEAD_RADIUS)
    ax.plot(
        *seg(to_display(T["L"][:3, 3].numpy()), to_display(T["R"][:3, 3].numpy())),
        color="0.2",
        lw=5,
        alpha=0.6,
    )
    for name, off in (
        ("L", (0.025, 0.015, 0.0)),
        ("R", (-0.025, 0.015, 0.0)),
        ("M", (0.0, 0.03, 0.0)),
    ):
        draw_triad(ax, T[name], name, 0.06, off, lw=3)
    setup(
        ax,
        centre + np.array([0.0, -0.04, -0.05]),
        0.15,
        24,
        -48,
        "Rig: cameras L, R and their middle frame M",
    )

    fig.text(
        0.5, 0.03,
        "x red, y green, z blue.  M: mean of the camera origins, geodesic midpoint of their "
        "rotations.  F: origin below M on the floor, y_F = up, z_F = horizontal heading of x_M, "
        "x_F = y_F x z_F.",
        ha="center", fontsize=10,
    )  # fmt: skip
    fig.subplots_adjust(left=0.0, right=1.0, top=0.93, bottom=0.07, wspace=0.0)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
