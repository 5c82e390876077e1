"""A five-step tour of egogeom: a fisheye past 180 degrees, the rig frames, and 2.5D -> 3D.

Run it with ``python examples/quickstart.py``; it needs only the core install and takes seconds.
"""

from __future__ import annotations

import math

import torch

from egogeom import frames, se3
from egogeom.cameras import KannalaBrandt
from egogeom.keypoints import unproject_25d


def rot_x(angle: float) -> torch.Tensor:
    """Rotation about the x axis as a 4x4 transform."""
    c, s = math.cos(angle), math.sin(angle)
    R = torch.tensor([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]], dtype=torch.float64)
    return se3.from_Rt(R, torch.zeros(3, dtype=torch.float64))


def main() -> None:
    torch.set_printoptions(precision=4, sci_mode=False)

    # 1. A Kannala-Brandt fisheye as the FRAME dataset stores it (K, d); the lens covers 200 deg.
    K = torch.tensor([[72.0, 0.0, 127.5], [0.0, 72.0, 127.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    d = torch.tensor([0.012, -0.003, 0.0005, -0.00003], dtype=torch.float64)
    cam = KannalaBrandt.from_K_d(K, d, width=256, height=256, theta_limit=math.radians(100))
    print(f"1. camera: {cam}\n   field of view {math.degrees(float(cam.fov)):.1f} deg")

    # 2. Points up to 100 degrees off the optical axis project and come back exactly (unit rays).
    angles = torch.deg2rad(torch.tensor([0.0, 45.0, 89.0, 91.0, 100.0], dtype=torch.float64))
    points = torch.stack([torch.sin(angles), torch.zeros_like(angles), torch.cos(angles)], -1) * 1.5
    uv, valid = cam.project(points)
    rays, _ = cam.unproject(uv)
    # Angle between rays via atan2(|a x b|, a . b): acos loses half the digits near 0.
    cross = torch.linalg.cross(rays, points, dim=-1).norm(dim=-1)
    err = torch.rad2deg(torch.atan2(cross, (rays * points).sum(-1)))
    print("2. incidence (deg) -> pixel u, round-trip error (deg):")
    for a, u, e, ok in zip(torch.rad2deg(angles), uv[:, 0], err, valid, strict=True):
        print(
            f"   {float(a):6.1f} -> u = {float(u):7.2f}   error {float(e):.1e}   valid={bool(ok)}"
        )

    # 3. The rig: cameras 4 cm left/right of the middle frame M, pitched 40 degrees down.
    T_device_left = se3.compose(
        se3.from_Rt(
            torch.eye(3, dtype=torch.float64), torch.tensor([-0.04, 0.0, 0.0], dtype=torch.float64)
        ),
        rot_x(-math.radians(40)),
    )
    T_device_right = se3.compose(
        se3.from_Rt(
            torch.eye(3, dtype=torch.float64), torch.tensor([0.04, 0.0, 0.0], dtype=torch.float64)
        ),
        rot_x(-math.radians(40)),
    )
    rig = frames.EgoRig(
        T_device_left=T_device_left, T_device_right=T_device_right, cameras=(cam, cam)
    )
    # A level headset 1.6 m above the floor (world y up). M is camera-like: x to the wearer's
    # right, y down, z forward, so a level head has R_world_device = diag(1, -1, -1).
    R_level = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    T_world_device = se3.from_Rt(R_level, torch.tensor([0.3, 1.6, -0.2], dtype=torch.float64))
    T_world_floor = rig.T_world_floor(T_world_device)
    print("3. floor frame F (origin on the floor under M, y = up):\n", T_world_floor)

    # 4. A joint seen by the left camera, expressed in F: its height above the floor is F's y.
    T_world_left, _ = rig.camera_poses(T_world_device)
    joint_left = torch.tensor([[0.1, 0.3, 0.6]], dtype=torch.float64)
    joint_floor = se3.transform_points(
        se3.compose(se3.inverse(T_world_floor), T_world_left), joint_left
    )
    print(
        f"4. a joint in L {joint_left.tolist()} is {float(joint_floor[0, 1]):.3f} m above the floor"
    )

    # 5. 2.5D -> 3D: a heatmap peaked where the joint projects, a depth map holding its range.
    uv_joint, _ = cam.project(joint_left)
    h = w = 16
    cells_u = (uv_joint[0, 0] + 0.5) / 16 - 0.5  # pixel -> feature-cell coordinates (stride 16)
    cells_v = (uv_joint[0, 1] + 0.5) / 16 - 0.5
    yy, xx = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    heatmap = -((xx - cells_u) ** 2 + (yy - cells_v) ** 2) / (2 * 1.0**2)
    depth = torch.full((1, h, w), float(joint_left.norm()), dtype=torch.float64)
    out = unproject_25d(cam, heatmap[None], depth)
    print(f"5. recovered joint {out.points.tolist()} (true {joint_left.tolist()})")


if __name__ == "__main__":
    main()
