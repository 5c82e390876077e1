"""Camera kernels: egogeom (eager and compiled) vs kornia vs OpenCV on the same points, same run.

    python benchmarks/bench_cameras.py [--n 1000000] [--repeats 5] [--threads 2] [--no-compile]

Kannala-Brandt: the median time (ms) of project, unproject and project forward+backward for
float32 and float64, eagerly and with the compiled kernels (``egogeom.cameras.compiled_kernels``;
their one-off compile time is printed apart), the ratio of egogeom's time to each peer (< 1:
egogeom is faster) and to a memory copy of the op's input and output bytes into pre-allocated
buffers (how far the op is from the memory limit). Then the same lens as OCam, Double Sphere and
EUCM (fitted), a dense 1024 x 1024 ray map (``pixel_rays``) against OpenCV undistorting the
same pixels, CUDA rows (CUDA events) when a GPU is present, and the max ray error per incidence
angle for each implementation (the peers route through the z = 1 plane and mirror points past
90 degrees).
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

from egogeom.cameras import EUCM, CameraModel, DoubleSphere, KannalaBrandt, OCam, compiled_kernels
from egogeom.cameras import fit as fit_camera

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


COMPILE_SECONDS: dict[str, float] = {}


def timeit(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median ms of each function; the candidates alternate within every repeat so that they
    share the same machine load (the CPUs may be shared). The warm-up call's time of a compiled
    candidate (its compilation, or a cache hit) goes to ``COMPILE_SECONDS``."""
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()  # warm-up (allocator, first-call dispatch, compilation)
        if "compiled" in name:
            COMPILE_SECONDS[name] = COMPILE_SECONDS.get(name, 0.0) + time.perf_counter() - t0
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: 1e3 * statistics.median(ts) for name, ts in times.items()}


def copier(*tensors: torch.Tensor) -> Callable[[], None]:
    """A copy of the tensors' bytes into pre-allocated buffers: the memory an op must move."""
    pairs = [(t.clone(), torch.empty_like(t)) for t in tensors]

    def run() -> None:
        for src, dst in pairs:
            dst.copy_(src)

    return run


def compiled(fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` run with the compiled camera kernels."""

    def run() -> object:
        with compiled_kernels():
            return fn()

    return run


def forward_backward(project: Callable[[torch.Tensor], torch.Tensor], pts: torch.Tensor):
    def run() -> None:
        p = pts.detach().requires_grad_(True)
        project(p).sum().backward()

    return run


def bench_dtype(dtype: torch.dtype, pts64: torch.Tensor, repeats: int, compile_: bool) -> list:
    """Rows (dtype, op, ours, kornia, cv2, copy) of Kannala-Brandt for one dtype; ``op`` ends
    in " compiled" for the compiled kernels."""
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

    ours = {
        "project": lambda: cam.project(pts),
        "unproject": lambda: cam.unproject(uv),
        "project fwd+bwd": forward_backward(lambda p: cam.project(p)[0], pts),
    }
    peers = {
        "project": {
            "kornia": lambda: kcam.project(Vector3(pts)),
            "cv2": lambda: cv2.fisheye.projectPoints(pts_np, zero, zero, K, D),
        },
        "unproject": {
            "kornia": lambda: kcam.unproject(Vector2(uv), depth),
            "cv2": lambda: cv2.fisheye.undistortPoints(uv_np, K, D),
        },
        "project fwd+bwd": {
            "kornia": forward_backward(lambda p: kcam.project(Vector3(p)).data, pts),
        },
    }
    t: dict[tuple[str, str], float] = {}
    for op, fn in ours.items():
        fns = {"egogeom": fn, **peers[op]}
        if compile_:
            fns[f"KannalaBrandt {op} {dtype} compiled"] = compiled(fn)
        for name, ms in timeit(fns, repeats).items():
            t[(op, "egogeom compiled" if "compiled" in name else name)] = ms
    # the bytes each op must move at least: read the points (uv), write the pixels (rays)
    copy = timeit({"copy": copier(pts, uv)}, repeats)["copy"]
    dt = str(dtype).replace("torch.", "")
    rows = []
    for op in ours:
        for variant in ("egogeom", "egogeom compiled"):
            if (op, variant) in t:
                label = op if variant == "egogeom" else f"{op} compiled"
                rows.append(
                    (dt, label, t[(op, variant)], t.get((op, "kornia")), t.get((op, "cv2")), copy)
                )
    rows.append((dt, "memory copy", copy, None, None, copy))
    return rows


def model_rows(cam: CameraModel, pts: torch.Tensor, repeats: int, compile_: bool) -> list:
    uv, _ = cam.project(pts)
    name = type(cam).__name__
    fns = {
        f"{name} project": lambda: cam.project(pts),
        f"{name} unproject": lambda: cam.unproject(uv),
    }
    if compile_:
        fns |= {f"{op} compiled": compiled(fn) for op, fn in fns.items()}
    t = timeit({**fns, "copy": copier(pts, uv)}, repeats)
    return [("float32", op, ms, None, None, t["copy"]) for op, ms in t.items() if op != "copy"]


def other_models(pts64: torch.Tensor, repeats: int, compile_: bool) -> list:
    """Rows of the same lens fitted as OCam, Double Sphere and EUCM (float32); OCam also with
    its compiled kernels."""
    kb = make_camera(torch.float64)
    rows = []
    for model in (OCam, DoubleSphere, EUCM):
        cam = fit_camera(kb, model, max_theta=math.radians(95.0))[0].to(torch.float32)
        rows += model_rows(cam, pts64.float(), repeats, compile_ and model is OCam)
    return rows


def dense_map(repeats: int, compile_: bool) -> list:
    """A 1024 x 1024 ray map (``pixel_rays``, float32) vs OpenCV undistorting the same pixels."""
    cam = make_camera(torch.float32).resized(1024, 1024)
    grid = cam.pixel_grid().reshape(-1, 2)
    K, D = cam.to_opencv()
    grid_np = grid.numpy().reshape(-1, 1, 2)
    fns = {
        "egogeom": lambda: cam.pixel_rays(),
        "cv2": lambda: cv2.fisheye.undistortPoints(grid_np, K, D),
        "copy": copier(grid, torch.empty(len(grid), 3)),
    }
    if compile_:
        fns["pixel_rays compiled"] = compiled(lambda: cam.pixel_rays())
    t = timeit(fns, repeats)
    rows = [("float32", "pixel_rays 1024^2", t["egogeom"], None, t["cv2"], t["copy"])]
    if compile_:
        rows.append(
            ("float32", "pixel_rays compiled", t["pixel_rays compiled"], None, t["cv2"],
             t["copy"])
        )  # fmt: skip
    return rows


def cuda_rows(pts64: torch.Tensor, repeats: int) -> list:
    """Kannala-Brandt project / unproject / forward+backward on the GPU, timed by CUDA events
    (median ms), vs kornia on the same device."""
    return device_rows(pts64, repeats, torch.device("cuda"))


def device_rows(pts64: torch.Tensor, repeats: int, dev: torch.device) -> list:
    """:func:`cuda_rows` on ``dev``: CUDA events on a GPU, the wall clock elsewhere (so that the
    same rows run, and are tested, on a machine without one)."""
    cam = make_camera(torch.float32).to(dev)
    kcam = cam.to_kornia()
    pts = pts64.float().to(dev)
    uv, _ = cam.project(pts)
    depth = pts[:, 2].contiguous()
    ops = {
        "project": (lambda: cam.project(pts), lambda: kcam.project(Vector3(pts))),
        "unproject": (lambda: cam.unproject(uv), lambda: kcam.unproject(Vector2(uv), depth)),
        "project fwd+bwd": (
            forward_backward(lambda p: cam.project(p)[0], pts),
            forward_backward(lambda p: kcam.project(Vector3(p)).data, pts),
        ),
        "memory copy": (copier(pts, uv), None),
    }

    def event_ms(fn: Callable[[], object]) -> float:
        for _ in range(3):
            fn()
        times = []
        for _ in range(repeats):
            if dev.type != "cuda":
                t0 = time.perf_counter()
                fn()
                times.append((time.perf_counter() - t0) * 1e3)
                continue
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            fn()
            end.record()
            torch.cuda.synchronize()
            times.append(start.elapsed_time(end))
        return statistics.median(times)

    copy = event_ms(ops["memory copy"][0])
    rows = []
    label = f"{dev.type} f32"
    for op, (ours, peer) in ops.items():
        rows.append(
            (label, op, event_ms(ours), None if peer is None else event_ms(peer), None, copy)
        )
    return rows


def sample_points(n: int) -> torch.Tensor:
    """``(n, 3)`` float64 points with incidence angles in [0, 85] degrees at 0.5-3.5 m (seeded)."""
    g = torch.Generator().manual_seed(0)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * math.radians(85.0)
    phi = torch.rand(n, generator=g, dtype=torch.float64) * 2 * math.pi
    return rays_at(theta, phi) * (0.5 + 3 * torch.rand(n, 1, generator=g, dtype=torch.float64))


def bench(n: int, repeats: int, compile_: bool) -> None:
    pts64 = sample_points(n)
    rows = [
        row
        for dtype in (torch.float32, torch.float64)
        for row in bench_dtype(dtype, pts64, repeats, compile_)
    ]
    rows += other_models(pts64, repeats, compile_) + dense_map(repeats, compile_)
    if torch.cuda.is_available():
        rows += cuda_rows(pts64, repeats)
    print(
        f"\n{n:.0e} points, theta in [0, 85] deg, {torch.get_num_threads()} threads, "
        f"median of {repeats}; Kannala-Brandt unless named"
        + ("" if torch.cuda.is_available() else "; no GPU: no CUDA rows")
    )
    print(
        f"{'dtype':9} {'op':24} {'egogeom ms':>11} {'kornia ms':>10} {'cv2 ms':>8} "
        f"{'ours/kornia':>12} {'ours/cv2':>9} {'ours/copy':>10}"
    )

    def cell(v: float | None, width: int, digits: int) -> str:
        return f"{v:{width}.{digits}f}" if v is not None else f"{'-':>{width}}"

    for dt, op, ours, kor, cv, copy in rows:
        print(
            f"{dt:9} {op:24} {ours:11.1f} {cell(kor, 10, 1)} {cell(cv, 8, 1)} "
            f"{cell(kor and ours / kor, 12, 2)} {cell(cv and ours / cv, 9, 2)} "
            f"{ours / copy:10.1f}"
        )
    if COMPILE_SECONDS:
        print("first compiled call (compilation or a disk-cache hit), seconds:")
        for name, sec in COMPILE_SECONDS.items():
            print(f"  {name:48} {sec:6.1f}")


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
    parser.add_argument(
        "--no-compile", action="store_true", help="skip the compiled-kernel rows (no compiling)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    bench(args.n, args.repeats, not args.no_compile)
    accuracy()


if __name__ == "__main__":
    main()
