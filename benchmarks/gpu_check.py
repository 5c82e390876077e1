"""One GPU check in one run (under 8 minutes on one GPU, nothing downloaded): training speed of
the stereo backbone, FRAME's streaming latency, and the camera kernels on the device.

    python benchmarks/gpu_check.py [--out DIR] [--data DIR | --source synth|toy] [--precision P]
    python benchmarks/gpu_check.py --write-data DIR     # only make the dataset (any machine)
    python benchmarks/gpu_check.py --tiny               # CPU smoke run (tests)

Rows (printed; with ``--out``, ``gpu_check.md`` and ``gpu_check.json``, each written atomically):

* **train**: the ``paper`` stereo backbone preset (``stereo_preset("paper")``: ResNet-50 trunk
  without weight files, both views, 256 x 256, batch 16) trains ``--steps`` (200) optimizer steps
  through :func:`egogeom_models.training.train`, the loop's public API, in the preset's mixed
  precision on CUDA (``16-mixed``, the reference's; ``--precision`` overrides it) and float32 on
  a CPU. Steps/s two ways:
  over the whole call (model build, first decode of the data, checkpoints included) and at
  steady state (the loop's log timestamps, every ``log_every`` steps: intervals inside one epoch
  after the first, so neither the epoch-end checkpoints nor the first pass, which decodes and
  memoizes the items, count; the loop reads the loss every step, a device sync). Peak memory:
  ``torch.cuda.max_memory_allocated``. The data: generated with :mod:`egogeom.synth` at 256 px
  (4 actors x 2 actions x 64 frames, 512 stereo frames; ``--source toy`` writes random images of
  the same layout and size instead, seconds rather than about a minute), or ``--data DIR``
  prepared beforehand with ``--write-data`` (e.g. on a machine that has the generator's
  dependencies).
* **stream**: FRAME at ``paper`` size (backbone + STF, :class:`StreamingFRAME`) streams
  ``--stream-frames`` (500) frames at batch 1, eager and ``torch.compile``'d: median / p90 ms
  by CUDA events, beside the paper's 2.68 ms (RTX 3090), and the largest difference of its first
  streamed poses to the batched model's (``benchmarks/bench_inference.py``'s ``build_frame`` and
  ``measure``, not a copy). :func:`extra_streaming_models` adds the FRAME reference
  implementation's architecture as egogeom imports it (``framevision``: its decoder and
  fixed-point unprojection, the STF with feed-forward 2048; random weights, which do not change
  the time).
* **cameras**: the Kannala-Brandt kernels' device rows of ``benchmarks/bench_cameras.py``
  (project, unproject, forward+backward, a memory copy; egogeom against kornia), by CUDA events.

On a CPU (``--tiny``: the ``tiny`` presets, a few steps and frames) the same code runs with wall
times, and memory reads ``n/a``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

from egogeom.atomic import atomic_write_text
from egogeom_models.config import TrainConfig, stereo_preset
from egogeom_models.interop import framevision as fv
from egogeom_models.models import FRAME, FRAMEConfig
from egogeom_models.training import read_jsonl, train

HERE = Path(__file__).resolve().parent
#: The paper's FRAME latency (RTX 3090, batch 1).
PAPER_FRAME_MS = 2.68


def sibling(name: str) -> ModuleType:
    """Imports ``benchmarks/<name>.py`` (the benchmarks are scripts, not a package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while it executes
    spec.loader.exec_module(module)
    return module


@dataclasses.dataclass(frozen=True)
class Sizes:
    """What one run does: the model preset, the data, the steps and the frames."""

    preset: str
    synth: dict[str, Any]
    steps: int
    log_every: int
    stream_frames: int
    warmup: int
    camera_points: int
    camera_repeats: int


FULL = Sizes(
    "paper",
    dict(n_actors=4, sessions=1, actions=2, frames=(64, 64), resolution=256, clips=(1, 1)),
    steps=200,
    log_every=8,  # divides the 32 steps of an epoch (512 frames / batch 16)
    stream_frames=500,
    warmup=20,
    camera_points=1_000_000,
    camera_repeats=20,
)
TINY = Sizes(
    "tiny",
    dict(n_actors=2, sessions=1, actions=1, frames=(8, 8), resolution=64, clips=(1, 1)),
    steps=8,
    log_every=1,
    stream_frames=5,
    warmup=1,
    camera_points=2000,
    camera_repeats=1,
)


# ------------------------------------------------------------------------------------- data
def write_data(root: Path, source: str, sizes: Sizes) -> str:
    """Generates the training set under ``root``; returns what it is, in words."""
    s = sizes.synth
    n_frames = s["n_actors"] * s["sessions"] * s["actions"] * s["frames"][0]
    res = s["resolution"]
    if source == "synth":
        from egogeom.synth.generate import generate_dataset

        rep = generate_dataset(
            root, "tiny", seed=0, workers=min(8, os.cpu_count() or 1), progress=False, **s
        )
        return f"egogeom.synth, {rep.frames or n_frames} stereo frames at {res} px"
    if source == "toy":
        from egogeom.io.toy import write_toy_dataset

        sequences = tuple(f"actor{i:02d}_seq1" for i in range(s["n_actors"]))
        actions = tuple(f"a{i}" for i in range(s["actions"]))
        write_toy_dataset(root, sequences, actions, s["frames"][0], image_size=(res, res))
        return f"egogeom.io.toy random images, {n_frames} stereo frames at {res} px"
    raise ValueError(f"--source: expected 'synth' or 'toy', got {source!r}")


# ------------------------------------------------------------------------------------ train
def train_config(
    sizes: Sizes, data: Path, out: Path, device: str, precision: str | None
) -> TrainConfig:
    """The stereo backbone preset, without weight files, on ``data`` for ``sizes.steps``, in
    ``precision`` (None: the preset's on CUDA, float32 elsewhere)."""
    cfg = stereo_preset(sizes.preset)
    cfg = dataclasses.replace(
        cfg,
        model=sibling("bench_inference").without_weight_files(cfg.model),
        data=dataclasses.replace(
            cfg.data,
            root=data,
            test_actors=(),
            val_actors=(),
            num_workers=0,
            image_cache_mb=4096.0,  # items memoized after the first pass
        ),
        optim=dataclasses.replace(cfg.optim, epochs=sizes.steps),  # max_steps stops first
        out=out,
        device=device,
        resume=False,
        max_steps=sizes.steps,
        checkpoint_every=0,
        log_every=sizes.log_every,
        progress=False,
        deterministic=False,  # throughput: cuDNN may pick its fastest kernels
        num_threads=None,
    )
    if precision is None:
        precision = cfg.precision if device.startswith("cuda") else "32"
    return dataclasses.replace(cfg, precision=precision)


def steady_rate(records: Sequence[dict[str, Any]]) -> float | None:
    """Steps/s over the logged intervals that lie inside one epoch, after the first epoch (or,
    when the run has one epoch, after its first interval)."""
    recs = [r for r in records if r.get("kind") == "train"]
    pairs = [(a, b) for a, b in zip(recs, recs[1:], strict=False) if a["epoch"] == b["epoch"]]
    later = [(a, b) for a, b in pairs if a["epoch"] >= 1]
    keep = later or pairs[1:]
    secs = sum(b["time"] - a["time"] for a, b in keep)
    steps = sum(b["global_step"] - a["global_step"] for a, b in keep)
    return steps / secs if keep and secs > 0 else None


def train_row(
    sizes: Sizes, data: Path, data_note: str, device: torch.device, precision: str | None
) -> dict[str, Any]:
    """The training row (see the module docstring)."""
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    with tempfile.TemporaryDirectory(prefix="gpu_check_run_") as tmp:
        cfg = train_config(sizes, data, Path(tmp) / "run", str(device), precision)
        t0 = time.perf_counter()
        res = train(cfg)
        wall = time.perf_counter() - t0
        steady = steady_rate(read_jsonl(Path(tmp) / "run" / "log.jsonl"))
    losses = [h["loss"] for h in res.history]
    W, H = cfg.data.image_size or (0, 0)
    return {
        "check": "train",
        "name": f"{sizes.preset} stereo backbone, batch {cfg.optim.batch_size}, {W}x{H} stereo",
        "steps": res.global_step,
        "steps_per_s": res.global_step / wall,
        "steady_steps_per_s": steady,
        "peak_memory_gib": (
            torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None
        ),
        "precision": cfg.precision,
        "data": data_note,
        "first_loss": losses[0],
        "last_loss": losses[-1],
        "all_losses_finite": all(math.isfinite(v) for v in losses),
    }


# ---------------------------------------------------------------------------------- stream
def build_framevision(config: str, device: torch.device) -> Any:
    """The reference's released architecture as egogeom imports it (``paper``), or the same
    structure scaled down (other configs: timm-style stages of width 8, one block each, an STF
    of width 32 over the config's STF window), untrained, as a ``bench_inference.Built``."""
    bench = sibling("bench_inference")
    preset, size = bench.CONFIGS[config]
    if preset == "paper":
        cfg = fv.frame_config()
    else:
        window = stereo_preset(preset, "stf").model.window
        encoder = {**fv.BACKBONE_NETWORK["encoder"], "layers": [1, 1, 1, 1]}
        encoder["channels"] = [8, 16, 32, 64]
        bb = {**fv.BACKBONE_NETWORK, "encoder": encoder}
        stf = {**fv.STF_NETWORK, "time_steps": window, "embed_dim": 32, "num_heads": 4}
        cfg = FRAMEConfig(fv.backbone_config(bb), fv.stf_config({**stf, "num_layers": 1}))
    return bench.build_step(FRAME(cfg), size, device)


def extra_streaming_models() -> list[Any]:
    """Further streaming rows beside our FRAME: ``bench_inference.BenchEntry`` items whose
    ``build(config, device)`` returns a ``Built``; today the reference's architecture."""
    bench = sibling("bench_inference")
    note = "the FRAME reference's architecture, imported (egogeom_models.interop.framevision)"
    return [bench.BenchEntry("framevision", build_framevision, note)]


def stream_rows(
    sizes: Sizes, device: torch.device, compile_timeout: float, compile_: bool = True
) -> list[dict]:
    """Our FRAME's streaming rows (eager, and compiled unless ``compile_`` is off) and those of
    :func:`extra_streaming_models`."""
    bench = sibling("bench_inference")
    entries = [bench.ENTRIES["frame"], *extra_streaming_models()]
    rows = []
    for entry in entries:
        built = entry.build(sizes.preset, device)
        for compiled in (False, True) if compile_ else (False,):
            r = bench.measure(
                built, device, sizes.stream_frames, sizes.warmup, compiled, compile_timeout
            )
            rows.append(
                {
                    "check": "stream",
                    "name": f"{entry.name} ({sizes.preset})",
                    "compile": compiled,
                    "frames": sizes.stream_frames,
                    "params": built.params,
                    "paper_ms": PAPER_FRAME_MS,
                    **r,
                }
            )
        del built
    return rows


# --------------------------------------------------------------------------------- cameras
def camera_rows(sizes: Sizes, device: torch.device) -> list[dict]:
    """bench_cameras' device rows (CUDA events on a GPU, the wall clock on a CPU)."""
    cams = sibling("bench_cameras")
    pts = cams.sample_points(sizes.camera_points)
    if device.type == "cuda":
        raw = cams.cuda_rows(pts, sizes.camera_repeats)
    else:
        raw = cams.device_rows(pts, sizes.camera_repeats, device)
    return [
        {
            "check": "cameras",
            "name": f"{label} {op}",
            "points": sizes.camera_points,
            "ms": ours,
            "kornia_ms": kornia,
            "ours_over_copy": ours / copy,
        }
        for label, op, ours, kornia, _, copy in raw
    ]


# ---------------------------------------------------------------------------------- report
def fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def markdown(report: dict[str, Any]) -> str:
    """The report as markdown: a header with the device, then one table per check."""
    lines = [
        f"# GPU check: {report['device_name']}",
        "",
        f"device {report['device']}, torch {report['torch']}, {report['date']}, "
        f"{'tiny (CPU smoke run)' if report['tiny'] else 'full'}; timer: {report['timer']}",
        "",
        "| train | steps | steps/s (whole call) | steps/s (steady) | peak GPU memory GiB | "
        "precision | data | loss first / last |",
        "|---|---:|---:|---:|---:|---|---|---|",
    ]
    t = report["train"]
    lines.append(
        f"| {t['name']} | {t['steps']} | {fmt(t['steps_per_s'])} | "
        f"{fmt(t['steady_steps_per_s'])} | {fmt(t['peak_memory_gib'])} | {t['precision']} | "
        f"{t['data']} | {fmt(t['first_loss'], 4)} / {fmt(t['last_loss'], 4)} |"
    )
    lines += [
        "",
        "| stream | compile | frames | params | median ms | p90 ms | paper ms | "
        "max abs diff to batched (mm) | compile s |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["stream"]:
        c = "on" if r["compile"] else "off"
        if "error" in r:
            lines.append(f"| {r['name']} | {c} | {r['frames']} | {r['params']:,} | {r['error']} |")
            continue
        d = r["max_abs_diff_m"]
        lines.append(
            f"| {r['name']} | {c} | {r['frames']} | {r['params']:,} | {fmt(r['median_ms'])} | "
            f"{fmt(r['p90_ms'])} | {fmt(r['paper_ms'])} | "
            f"{'n/a' if d is None else f'{d * 1e3:.1e}'} | "
            f"{fmt(r['compile_s'], 1) if r['compile'] else '—'} |"
        )
    lines += [
        "",
        "| cameras (Kannala-Brandt, float32) | points | egogeom ms | kornia ms | egogeom / copy |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in report["cameras"]:
        lines.append(
            f"| {r['name']} | {r['points']:,} | {fmt(r['ms'], 3)} | {fmt(r['kornia_ms'], 3)} | "
            f"{fmt(r['ours_over_copy'])} |"
        )
    return "\n".join(lines) + "\n"


def write_report(out: Path, report: dict[str, Any]) -> tuple[Path, Path]:
    """``out/gpu_check.md`` and ``out/gpu_check.json``, each written atomically."""
    md = atomic_write_text(out / "gpu_check.md", markdown(report))
    js = atomic_write_text(out / "gpu_check.json", json.dumps(report, indent=2) + "\n")
    return md, js


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="tiny presets, few steps (CPU tests)")
    ap.add_argument("--out", type=Path, default=None, help="folder for gpu_check.md/.json")
    ap.add_argument(
        "--data", type=Path, default=None, help="train on this FRAME-layout dataset as it is"
    )
    ap.add_argument(
        "--source",
        default="synth",
        choices=["synth", "toy"],
        help="what to generate without --data: egogeom.synth renders or random toy images",
    )
    ap.add_argument(
        "--write-data", type=Path, default=None, help="only generate the dataset into this folder"
    )
    ap.add_argument(
        "--precision",
        default=None,
        choices=["32", "16-mixed", "bf16-mixed"],
        help="TrainConfig.precision of the training row (default: the preset's on CUDA, 16-mixed "
        "for paper; 32 on a CPU)",
    )
    ap.add_argument(
        "--device",
        default="cuda" if torch.cuda.is_available() else "cpu",
        help="torch device (default: cuda when present)",
    )
    ap.add_argument(
        "--compile-timeout", type=float, default=300.0, help="seconds for a torch.compile"
    )
    ap.add_argument(
        "--no-compile",
        action="store_true",
        help="no torch.compile'd streaming row (CPU tests: compiling takes a minute there)",
    )
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    sizes = TINY if args.tiny else FULL
    if args.write_data is not None:
        print(write_data(args.write_data, args.source, sizes))
        return {}
    device = torch.device(args.device)
    precision = args.precision
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor()
    report: dict[str, Any] = {
        "device": str(device),
        "device_name": name or platform.machine(),
        "torch": torch.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "tiny": args.tiny,
        "timer": "CUDA events" if device.type == "cuda" else "wall clock",
    }
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="gpu_check_data_") as tmp:
        data = args.data
        if data is None:
            data = Path(tmp) / "data"
            note = write_data(data, args.source, sizes)
        elif not data.is_dir():
            raise SystemExit(f"--data: {data} is not a folder")
        else:
            note = f"{data} (given)"
        report["train"] = train_row(sizes, data, note, device, precision)
    report["stream"] = stream_rows(sizes, device, args.compile_timeout, not args.no_compile)
    report["cameras"] = camera_rows(sizes, device)
    report["seconds"] = time.perf_counter() - t0
    text = markdown(report)
    print(text)
    print(f"{report['seconds']:.0f} s in all")
    if args.out is not None:
        for path in write_report(args.out, report):
            print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
