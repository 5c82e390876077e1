"""Kannala-Brandt camera: egogeom vs kornia vs OpenCV on the same points, same run.

    python benchmarks/bench_cameras.py [--n 1000000] [--repeats 5] [--threads 2]

Prints the median time (ms) of project, unproject and project forward+backward for float32 and
float64, the ratio of egogeom's time to each peer (< 1: egogeom is faster) and to a memory copy
of the op's input and output bytes into pre-allocated buffers (how far the op is from the memory
limit), then the max ray error per incidence angle for each implementation (the peers route
through the z = 1 plane and mirror points past 90 degrees).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np
import torch
from kornia.geometry.vector import Vector2, Vector3

from egogeom.cameras import KannalaBrandt

K_LENS = [0.021, -0.0046, 0.00071, -0.000052]


def make_camera(dtype: torch.dtype) -> KannalaBrandt:
    return KannalaBrandt(
        fx=torch.tensor(190.0, dtype=dtype),
        fy=193.0,
        cx=319.5,
        cy=317.0,
        k=torch.tensor(K_LENS, dtype=dtype),
        skew=0.0,
        width=640,
        height=640,
    )


def rays_at(theta: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    return torch.stack([theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()], -1)


def timeit(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median ms of each function; the candidates alternate within every repeat so that they
    share the same machine load (the CPUs may be shared)."""
    for fn in fns.values():
        fn()  # warm-up (allocator, first-call dispatch)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: 1e3 * statistics.median(ts) for name, ts in times.items()}


def bench_dtype(dtype: torch.dtype, pts64: torch.Tensor, repeats: int) -> list[tuple]:
    """Rows (dtype, op, ours, kornia, cv2, ours/kornia, ours/cv2) for one dtype."""
    rows: list[tuple] = []
    n = len(pts64)
    cam = make_camera(dtype)
    kcam = cam.to_kornia()
    pts = pts64.to(dtype)
    uv, _ = cam.project(pts)
    depth = pts[:, 2].contiguous()
    K, D = cam.to_opencv()
    np_dtype = np.float32 if dtype == torch.float32 else np.float64
    pts_np = pts.numpy().reshape(n, 1, 3)
    uv_np = uv.numpy().reshape(n, 1, 2).astype(np_dtype)
    zero = np.zeros(3)

    def ours_fb() -> None:
        p = pts.detach().requires_grad_(True)
        cam.project(p)[0].sum().backward()

    def kornia_fb() -> None:
        p = pts.detach().requires_grad_(True)
        kcam.project(Vector3(p)).data.sum().backward()

    # the bytes each op must move at least: read the points (uv), write the pixels (rays)
    src3, dst3 = pts.clone(), torch.empty_like(pts)
    src2, dst2 = uv.clone(), torch.empty_like(uv)

    def copy_project() -> None:
        dst3.copy_(src3)
        dst2.copy_(src2)

    t: dict[tuple[str, str], float] = {}
    groups = {
        "project": {
            "egogeom": lambda: cam.project(pts),
            "kornia": lambda: kcam.project(Vector3(pts)),
            "cv2": lambda: cv2.fisheye.projectPoints(pts_np, zero, zero, K, D),
        },
        "unproject": {
            "egogeom": lambda: cam.unproject(uv),
            "kornia": lambda: kcam.unproject(Vector2(uv), depth),
            "cv2": lambda: cv2.fisheye.undistortPoints(uv_np, K, D),
        },
        "project fwd+bwd": {"egogeom": ours_fb, "kornia": kornia_fb},
        "memory copy": {"egogeom": copy_project},
    }
    for op, fns in groups.items():
        for name, ms in timeit(fns, repeats).items():
            t[(op, name)] = ms
    copy = t[("memory copy", "egogeom")]
    for op in ("project", "unproject", "project fwd+bwd"):
        ours = t[(op, "egogeom")]
        kor = t[(op, "kornia")]
        cv = t.get((op, "cv2"))
        rows.append(
            (
                str(dtype).replace("torch.", ""),
                op,
                ours,
                kor,
                cv,
                ours / kor,
                None if cv is None else ours / cv,
                ours / copy,
            )
        )
    rows.append(
        (str(dtype).replace("torch.", ""), "memory copy", copy, None, None, None, None, 1.0)
    )
    return rows


def bench(n: int, repeats: int) -> None:
    g = torch.Generator().manual_seed(0)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * math.radians(85.0)
    phi = torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi
    pts64 = rays_at(theta, phi) * (0.5 + 3 * torch.rand(n, 1, generator=g, dtype=torch.float64))
    rows = [
        row
        for dtype in (torch.float32, torch.float64)
        for row in bench_dtype(dtype, pts64, repeats)
    ]
    print(
        f"\n{n:.0e} points, theta in [0, 85] deg, {torch.get_num_threads()} threads, "
        f"median of {repeats}"
    )
    print(
        f"{'dtype':8} {'op':16} {'egogeom ms':>11} {'kornia ms':>10} {'cv2 ms':>8} "
        f"{'ours/kornia':>12} {'ours/cv2':>9} {'ours/copy':>10}"
    )

    def cell(v: float | None, width: int, digits: int) -> str:
        return f"{v:{width}.{digits}f}" if v is not None else f"{'-':>{width}}"

    for dt, op, ours, kor, cv, rk, rc, rm in rows:
        print(
            f"{dt:8} {op:16} {ours:11.1f} {cell(kor, 10, 1)} {cell(cv, 8, 1)} "
            f"{cell(rk, 12, 2)} {cell(rc, 9, 2)} {rm:10.1f}"
        )


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(2 * np.arcsin(np.clip(np.linalg.norm(a - b, axis=-1) / 2, 0, 1)))


def accuracy() -> None:
    """Max ray error (deg) of project -> unproject per incidence angle, float32 and float64."""
    print("\nround-trip ray error (max over 360 azimuths, degrees); peers return z = 1 points")
    print(
        f"{'theta':>6} {'egogeom f32':>12} {'egogeom f64':>12} {'kornia f64':>11} {'cv2 f64':>10}"
    )
    phi = torch.linspace(0, 2 * math.pi, 361, dtype=torch.float64)[:-1]
    for deg in range(0, 111, 10):
        theta = torch.full_like(phi, math.radians(deg))
        ray = rays_at(theta, phi)
        errs = []
        for dtype in (torch.float32, torch.float64):
            cam = make_camera(dtype)
            r, ok = cam.unproject(cam.project(ray.to(dtype))[0])
            errs.append(
                angle_deg(r.double().numpy(), ray.numpy()).max() if ok.all() else float("nan")
            )
        cam = make_camera(torch.float64)
        kcam = cam.to_kornia()
        # peers project through z = 1 (z < 0 is mirrored), then back to a z = 1 point
        uv_k = kcam.project(Vector3(ray)).data
        back_k = kcam.unproject(Vector2(uv_k), torch.ones(len(ray), dtype=torch.float64)).data
        K, D = cam.to_opencv()
        uv_c, _ = cv2.fisheye.projectPoints(
            ray.numpy().reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D
        )
        und = cv2.fisheye.undistortPoints(uv_c, K, D).reshape(-1, 2)
        back_c = np.concatenate([und, np.ones((len(und), 1))], -1)
        e_k = angle_deg(back_k.numpy(), ray.numpy()).max()
        e_c = angle_deg(back_c, ray.numpy()).max()
        print(f"{deg:6d} {errs[0]:12.2e} {errs[1]:12.2e} {e_k:11.2e} {e_c:10.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    bench(args.n, args.repeats)
    accuracy()


if __name__ == "__main__":
    main()
