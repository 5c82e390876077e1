"""Throughput of every metric on 1e6 frames x 15 joints (CPU or CUDA).

Usage: python benchmarks/bench_metrics.py [--frames 1000000] [--chunk 250000]
       [--dtype float32] [--device cpu] [--threads N]

Frames are laid out as sequences of 1000 frames (temporal metrics need a time axis) and
processed in chunks to bound memory. The peer for PA-MPJPE is the usual batched SVD
Umeyama (torch.linalg.svd with the det fix), measured in the same run; the ratio is printed.
"""

from __future__ import annotations

import argparse
import time

import torch

from egogeom import metrics as M


def svd_pa_mpjpe(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Peer: batched SVD Umeyama with reflection correction."""
    mp, mg = pred.mean(-2, keepdim=True), gt.mean(-2, keepdim=True)
    x, y = pred - mp, gt - mg
    u, s, vh = torch.linalg.svd(y.mT @ x)
    d = torch.sign(torch.linalg.det(u) * torch.linalg.det(vh))
    fix = torch.ones_like(s)
    fix[..., -1] = d
    r = (u * fix.unsqueeze(-2)) @ vh
    scale = (s * fix).sum(-1) / (x * x).sum((-2, -1))
    aligned = scale[..., None, None] * (x @ r.mT) + mg
    return torch.linalg.vector_norm(aligned - gt, dim=-1).mean() * 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000, help="frames timed in all")
    ap.add_argument("--chunk", type=int, default=250_000, help="frames per chunk (memory bound)")
    ap.add_argument("--seq-len", type=int, default=1000, help="frames per sequence")
    ap.add_argument(
        "--dtype", default="float32", choices=["float32", "float64"], help="floating type"
    )
    ap.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    ap.add_argument(
        "--threads", type=int, default=0, help="torch threads (0: leave torch's default)"
    )
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    dev = torch.device(args.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    n_chunks = max(1, args.frames // args.chunk)
    per_chunk = args.frames // n_chunks
    t_len = args.seq_len
    n_seq = max(1, per_chunk // t_len)
    frames = n_seq * t_len * n_chunks

    g = torch.Generator(device=dev).manual_seed(0)
    gt = torch.randn(n_seq, t_len, 15, 3, generator=g, device=dev, dtype=dtype) * 0.3
    gt[..., 1] += 0.9
    pred = gt + 0.05 * torch.randn(gt.shape, generator=g, device=dev, dtype=dtype)

    fps = 30.0
    metrics = {
        "mpjpe": lambda: M.mpjpe(pred, gt),
        "pa_mpjpe": lambda: M.pa_mpjpe(pred, gt),
        "pa_mpjpe (svd peer)": lambda: svd_pa_mpjpe(pred, gt),
        "pck": lambda: M.pck(pred, gt),
        "pck_auc": lambda: M.pck_auc(pred, gt),
        "jitter": lambda: M.jitter(pred),
        "jerk": lambda: M.jerk(pred, fps),
        "npp": lambda: M.npp(pred),
        "mpe": lambda: M.mpe(pred),
        "foot_sliding": lambda: M.foot_sliding(pred, fps),
    }
    for f in metrics.values():  # warm-up
        f()
    sync()
    print(
        f"{frames:,} frames x 15 joints, {args.dtype}, {dev}, {torch.get_num_threads()} threads, "
        f"{n_chunks} chunks of {n_seq} x {t_len} frames"
    )
    times = {}
    for name, f in metrics.items():
        t0 = time.perf_counter()
        for _ in range(n_chunks):  # same data per chunk: we time the kernels, not data generation
            f()
        sync()
        times[name] = time.perf_counter() - t0
    ours = sum(v for k, v in times.items() if "peer" not in k)
    for name, dt in times.items():
        print(f"  {name:22s} {dt * 1e3:9.1f} ms  {frames / dt:14,.0f} frames/s")
    print(f"  {'all seven (+auc, jerk)':22s} {ours * 1e3:9.1f} ms  {frames / ours:14,.0f} frames/s")
    print(f"  pa_mpjpe speed vs svd peer: {times['pa_mpjpe (svd peer)'] / times['pa_mpjpe']:.2f}x")
    # the peer is only a peer where it computes the same metric
    diff = float((M.pa_mpjpe(pred, gt) - svd_pa_mpjpe(pred, gt)).abs().max())
    print(f"  pa_mpjpe vs svd peer: max |difference| {diff:.3g} m")

    # Evaluator end to end on the same frames (one chunk, tracks of seq_len frames)
    ev = M.Evaluator(fps=fps, keep_errors=False)
    t0 = time.perf_counter()
    ev.update(
        pred.cpu(), gt.cpu(), sequence=[f"s{k}" for k in range(n_seq)], action="a", frame_index=0
    )
    ev.compute()
    dt = time.perf_counter() - t0
    print(
        f"  Evaluator update+compute on {n_seq * t_len:,} frames: {dt * 1e3:.1f} ms "
        f"({n_seq * t_len / dt:,.0f} frames/s)"
    )


if __name__ == "__main__":
    main()
