"""Dataset reading speed: ``egogeom.io.FrameDataset`` vs a naive per-frame loader, same run.

Builds a temporary FRAME-layout dataset (default 2 sequences x 2 actions x 300 frames, 128 px
stereo JPEGs), then reads windows of T frames (undersampled, as the STF input) in a shuffled
order, without and with images. The naive peer opens every npz file and JPEG of every frame each
time (FRAME's reference loader without its caches); both produce the same arrays (checked).
Prints frames/s of each and the ratio.

    python benchmarks/bench_io.py [--frames 300] [--size 128] [--window 20] [--windows 100]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from egogeom.io import FrameDataset, layout
from egogeom.io.toy import write_toy_dataset
from egogeom.skeleton import FRAME69, MO2CAP2


def _pose(path: Path, f: int) -> np.ndarray:
    with np.load(path, allow_pickle=False) as z:
        R, t = z["rotations"][f], z["translations"][f]
    T = np.eye(4, dtype=R.dtype)
    T[:3, :3], T[:3, 3] = R, t
    return T


def naive_window(root: Path, seq: str, act: str, frames: np.ndarray, images: bool) -> dict:
    """One window, opening every file of every frame (metadata once per window)."""
    sel = [FRAME69.index(n) for n in MO2CAP2.names]
    meta = layout.meta_dir(root, seq)
    for v in layout.VIEWS:  # intrinsics + rig, as any loader must
        json.loads((meta / "intrinsics" / f"{v}.json").read_text())
        with np.load(layout.transform_path(root, seq, v), allow_pickle=False) as z:
            z["rotations"], z["translations"]
    a = layout.action_dir(root, seq, act)
    out: dict[str, list] = {k: [] for k in ("jw", "jc", "j2", "m", "Tc", "Tct", "Tmt", "img")}
    for f in frames:
        with np.load(layout.joints_3d_path(a), allow_pickle=False) as z:
            out["jw"].append(z["translations"][f][sel])
        jc, j2, m, img = [], [], [], []
        for v in layout.VIEWS:
            with np.load(layout.joints_view_path(a, v), allow_pickle=False) as z:
                jc.append(z["joints3D_cc"][f][sel])
                j2.append(z["joints2D"][f][sel])
                m.append(z["masks"][f][sel])
            if images:
                with Image.open(layout.frame_path(a, v, int(f))) as im:
                    img.append(np.asarray(im.convert("RGB")))
        out["jc"].append(np.stack(jc))
        out["j2"].append(np.stack(j2))
        out["m"].append(np.stack(m))
        out["Tc"].append(np.stack([_pose(layout.pose_path(a, v), f) for v in layout.VIEWS]))
        out["Tct"].append(
            np.stack([_pose(layout.on_device_pose_path(a, v), f) for v in layout.VIEWS])
        )
        out["Tmt"].append(_pose(layout.on_device_pose_path(a, layout.MIDDLE), f))
        if images:
            out["img"].append(np.stack(img))
    return {k: np.stack(v) for k, v in out.items() if v}


def bench(fn, n_windows: int, window: int) -> float:
    t0 = time.perf_counter()
    for i in range(n_windows):
        fn(i)
    return n_windows * window / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sequences", type=int, default=2, help="toy sequences written")
    ap.add_argument("--actions", type=int, default=2, help="actions per sequence")
    ap.add_argument("--frames", type=int, default=300, help="frames per action")
    ap.add_argument("--size", type=int, default=128, help="image width and height (px)")
    ap.add_argument("--window", type=int, default=20, help="frames per window (T)")
    ap.add_argument("--undersample", type=int, default=2, help="frame step inside a window")
    ap.add_argument("--windows", type=int, default=100, help="windows timed per variant")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()
    span = (args.window - 1) * args.undersample + 1
    if args.frames < span:
        ap.error(
            f"--frames {args.frames}: a window of {args.window} x {args.undersample} spans {span}"
        )
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        seqs = [f"actor{i:02d}_seq1" for i in range(args.sequences)]
        acts = [f"action{j}" for j in range(args.actions)]
        t0 = time.perf_counter()
        write_toy_dataset(root, seqs, acts, args.frames, (args.size, args.size), seed=0)
        n_total = args.sequences * args.actions * args.frames
        print(
            f"dataset: {len(seqs)} sequences x {len(acts)} actions x {args.frames} frames, "
            f"{args.size}px stereo JPEGs ({n_total} frames), "
            f"written in {time.perf_counter() - t0:.1f} s"
        )
        print(
            f"windows: T={args.window}, undersample={args.undersample}, stride=1, shuffled; "
            f"torch threads={args.threads}"
        )
        rng = np.random.default_rng(0)
        variants = [
            ("without images", False, 0.0),
            ("with images", True, 0.0),
            ("with images, cache", True, 512.0),
        ]
        for label, images, cache_mb in variants:
            opts = dict(window=args.window, undersample=args.undersample, images=images)
            opts.update(dtype=torch.float64, decoder="pil", image_cache_mb=cache_mb)
            ds = FrameDataset(root, **opts)
            order = rng.permutation(len(ds))[: args.windows]
            # same arrays from both loaders
            s, a, f = ds.locate(int(order[0]))
            ref, ours = naive_window(root, s, a, f, images), ds[int(order[0])]
            np.testing.assert_array_equal(ref["jw"], ours["joints_world"].numpy())
            np.testing.assert_array_equal(ref["j2"], ours["joints_2d"].numpy())
            np.testing.assert_array_equal(ref["Tct"], ours["T_world_cam_tracked"].numpy())
            if images:
                np.testing.assert_array_equal(
                    ref["img"].transpose(0, 1, 4, 2, 3), ours["images"].numpy()
                )
            ds = FrameDataset(
                root, **opts
            )  # cold caches: loading the npz files (and first decodes) is timed too
            fps_ours = bench(lambda i, ds=ds, o=order: ds[int(o[i])], len(order), args.window)
            locs = [ds.locate(int(i)) for i in order]
            fps_naive = bench(
                lambda i, locs=locs, im=images: naive_window(root, *locs[i], im),
                len(order),
                args.window,
            )
            print(
                f"{label:19s}: FrameDataset {fps_ours:9.0f} frames/s | naive per-frame "
                f"{fps_naive:7.0f} frames/s | ratio {fps_ours / fps_naive:6.1f}x"
            )


if __name__ == "__main__":
    main()
