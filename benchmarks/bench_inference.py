"""Per-frame streaming latency of the pose models at batch 1 (CPU, or CUDA with CUDA events).

Usage: python benchmarks/bench_inference.py [--configs paper cpu] [--models frame egowholebody]
       [--compile both|on|off] [--steps 50] [--warmup 10] [--compile-timeout 300]
       [--device cpu|cuda] [--threads N] [--quick]

One row per (model, configuration, torch.compile on/off): median and p90 of the wall time of one
streaming step (one stereo frame and its tracked device pose in, one 3D pose out) after warm-up,
and the ratio of each row's median to the ``frame`` row of the same configuration and compile
setting, measured in the same run. Configurations:

* ``paper``: the paper's models (ResNet-50 trunk, 256 x 256 stereo; STF 8 layers x 512, T = 20);
* ``cpu``: the ``cpu`` presets (ResNet-18 width 16 at 96 x 96; STF 4 layers x 128, T = 20);
* ``tiny``: the ``tiny`` presets at 64 x 48 (CI; not in the default ``--configs``).

The models are untrained (latency does not depend on the weights). ``frame`` is
:class:`~egogeom_models.models.StreamingFRAME` (backbone on both views + STF over the ring
buffer); ``egowholebody`` is the monocular first stage of the same preset on the left image
(its ResNet front end; the EgoWholeBody paper's model is heavier). ``egoglass``, ``unrealego``
(heatmap networks + lifting autoencoder) and ``egoposeformer`` (frame L) are the baselines of
Tab. "methods" with the models of :func:`egogeom_models.config.baseline_experiment` at the same
input size (one stereo frame per step; the baselines keep no history). A compile that fails or
exceeds ``--compile-timeout`` is reported in its row instead of a time.

Later models add rows with :func:`register_entry` (name, builder); a builder returns a module and
a per-step input list, and the benchmark does the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import platform
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom.io import layout
from egogeom.io.toy import toy_rig
from egogeom_models.base import normalize_images
from egogeom_models.config import baseline_experiment, experiment, stereo_experiment
from egogeom_models.models import FRAME, EgoWholeBody, FRAMEConfig, StreamingFRAME
from egogeom_models.models.egoglass import EgoGlass
from egogeom_models.models.egoposeformer import EgoPoseFormer
from egogeom_models.models.unrealego import UnrealEgo

#: configuration name -> (preset, image size (W, H)).
CONFIGS: dict[str, tuple[str, tuple[int, int]]] = {
    "paper": ("paper", (256, 256)),
    "cpu": ("cpu", (96, 96)),
    "tiny": ("tiny", (64, 48)),  # CI-sized (examples/compare_methods.py --preset tiny)
}


@dataclasses.dataclass(frozen=True)
class Built:
    """What a builder returns: the step module and the inputs of each step (cycled)."""

    module: nn.Module
    inputs: Sequence[tuple[Tensor, ...]]
    params: int


@dataclasses.dataclass(frozen=True)
class BenchEntry:
    """A benchmark row: ``build(config, device) -> Built``."""

    name: str
    build: Callable[[str, torch.device], Built]
    note: str = ""


ENTRIES: dict[str, BenchEntry] = {}


def register_entry(entry: BenchEntry) -> BenchEntry:
    """Adds a row (the baselines register theirs; ``frame`` is the reference of the ratios)."""
    if entry.name in ENTRIES:
        raise ValueError(f"register_entry: {entry.name!r} is already registered")
    ENTRIES[entry.name] = entry
    return entry


# ----------------------------------------------------------------------------------- inputs
def rig(size: tuple[int, int], device: torch.device) -> tuple[KannalaBrandt, Tensor]:
    """A stereo fisheye rig at ``size``: cameras (batch (2,)) and ``T_middle_cam (2, 4, 4)``."""
    r = toy_rig(np.random.default_rng(0), *size)
    cams = KannalaBrandt.stack([r["cameras"][v] for v in layout.VIEWS], 0)  # (left, right)
    T = torch.stack([torch.as_tensor(r["T_middle_cam"][v]) for v in layout.VIEWS])
    return cams.to(device).to(torch.float32), T.to(device, torch.float32)


def stream(n: int, size: tuple[int, int], device: torch.device) -> list[tuple[Tensor, Tensor]]:
    """``n`` steps of uint8 stereo frames ``(1, 2, 3, H, W)`` and device poses ``(1, 4, 4)`` of
    a head walking forward and turning (prepared up front: no host work inside the timing)."""
    g = torch.Generator().manual_seed(0)
    W, H = size
    out = []
    for i in range(n):
        img = torch.randint(0, 256, (1, 2, 3, H, W), generator=g, dtype=torch.uint8)
        a = 0.02 * i
        T = torch.eye(4)
        T[0, 0], T[0, 2], T[2, 0], T[2, 2] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
        T[:3, 3] = torch.tensor([0.01 * i, 1.6, 0.03 * i])
        out.append((img.to(device), T[None].to(device)))
    return out


def _params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


# --------------------------------------------------------------------------------- builders
def build_frame(config: str, device: torch.device) -> Built:
    preset, size = CONFIGS[config]
    exp = stereo_experiment(preset)
    cfg = FRAMEConfig(backbone=exp.backbone.model, stf=exp.stf.model)
    model = FRAME(cfg).to(device).eval()
    cams, T = rig(size, device)
    step = StreamingFRAME(model.backbone, model.stf, cams, T).to(device).eval()
    return Built(step, stream(32, size, device), _params(model))


class MonocularStep(nn.Module):
    """The monocular first stage on one left image: ``images (1, 2, 3, H, W)`` uint8 -> ``(1, J,
    3)`` in L (the right view is ignored, so both rows take the same stream)."""

    def __init__(self, model: EgoWholeBody, camera: KannalaBrandt) -> None:
        super().__init__()
        if model.config.front_end != "resnet":
            raise ValueError("MonocularStep: only the ResNet front end is benchmarked here")
        self.model, self.camera = model, camera

    def forward(self, images: Tensor, T_world_device: Tensor) -> Tensor:
        x = normalize_images(images[:, 0])
        maps = self.model.head(self.model.trunk(x))
        return self.model.unproject(self.camera, maps.heatmaps[:, 0], maps.depthmaps[:, 0]).points


def build_egowholebody(config: str, device: torch.device) -> Built:
    preset, size = CONFIGS[config]
    model = EgoWholeBody(experiment(preset).backbone.model).to(device).eval()
    cams, _ = rig(size, device)
    step = MonocularStep(model, cams[0:1]).eval()
    return Built(step, stream(32, size, device), _params(model))


class BaselineStep(nn.Module):
    """A baseline :class:`~egogeom_models.base.PoseModel` on one stream step: ``images (1, 2, 3,
    H, W)`` uint8 and ``T_world_device (1, 4, 4)`` (the rig middle) -> ``(1, J, 3)`` in L. The
    cameras and extrinsics are fixed buffers of the step, as for ``frame``."""

    def __init__(self, model: nn.Module, cameras: KannalaBrandt, T_middle_cam: Tensor) -> None:
        super().__init__()
        self.model, self.cameras = model, cameras
        self.register_buffer("T_middle_cam", T_middle_cam[None])

    def forward(self, images: Tensor, T_world_device: Tensor) -> Tensor:
        batch = {
            "images": images[:, None],  # (1, T=1, 2, 3, H, W)
            "cameras": self.cameras,
            "T_world_middle_tracked": T_world_device[:, None],
            "T_middle_cam": self.T_middle_cam,
        }
        return self.model.predict_camera(batch, self.model(batch))


def _baseline(stage: str, cls: type[nn.Module]) -> Callable[[str, torch.device], Built]:
    def build(config: str, device: torch.device) -> Built:
        preset, _ = CONFIGS[config]
        run = baseline_experiment(preset)[stage]
        # The run's own input size (FRAME's, for every baseline).
        size = run.data.image_size
        assert size is not None
        cfg = run.model
        if hasattr(cfg, "heatmap_weights"):  # untrained: no stage-1 checkpoint to load
            cfg = dataclasses.replace(cfg, heatmap_weights=None)
        model = cls(cfg).to(device).eval()
        cams, T = rig(size, device)
        step = BaselineStep(model, cams.unsqueeze(0), T).to(device).eval()
        return Built(step, stream(32, size, device), _params(model))

    build.__name__ = f"build_{stage.split('-')[0]}"
    return build


build_egoglass = _baseline("egoglass-lifting", EgoGlass)
build_unrealego = _baseline("unrealego-lifting", UnrealEgo)
build_egoposeformer = _baseline("egoposeformer", EgoPoseFormer)

register_entry(BenchEntry("frame", build_frame, "StreamingFRAME: stereo backbone + STF"))
register_entry(
    BenchEntry("egowholebody", build_egowholebody, "monocular first stage (ResNet front end)")
)
register_entry(BenchEntry("egoglass", build_egoglass, "per-view ResNet heatmaps + lifting AE"))
register_entry(BenchEntry("unrealego", build_unrealego, "shared ResNet + stereo U-Net + lifter"))
register_entry(
    BenchEntry("egoposeformer", build_egoposeformer, "FPN + proposal + deformable refiner, L")
)


# ---------------------------------------------------------------------------------- timing
@contextlib.contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Raises ``TimeoutError`` in the main thread after ``seconds`` (0: no limit)."""
    if seconds <= 0:
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise TimeoutError(f"exceeded {seconds:.0f} s")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def measure(
    built: Built, device: torch.device, steps: int, warmup: int, compile_: bool, timeout: float
) -> dict[str, Any]:
    """Median/p90 latency (ms) of one step, or ``{"error": why}``."""
    fn: Callable[..., Tensor] = built.module
    inputs = built.inputs
    first_s = 0.0
    with torch.no_grad():
        if compile_:
            torch._dynamo.reset()
            fn = torch.compile(built.module, fullgraph=False)
            t0 = time.perf_counter()
            try:
                with deadline(timeout):
                    fn(*inputs[0])
            except Exception as err:  # noqa: BLE001 - any compile failure goes into the row
                torch._dynamo.reset()
                msg = str(err).strip().splitlines()[0] if str(err).strip() else ""
                return {"error": f"compile failed: {type(err).__name__}: {msg}"[:120]}
            first_s = time.perf_counter() - t0
        for i in range(warmup):
            fn(*inputs[i % len(inputs)])
        times = []
        if device.type == "cuda":
            torch.cuda.synchronize(device)
            events = [
                (torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True))
                for _ in range(steps)
            ]
            for i, (a, b) in enumerate(events):
                x = inputs[i % len(inputs)]
                a.record()
                fn(*x)
                b.record()
            torch.cuda.synchronize(device)
            times = [a.elapsed_time(b) for a, b in events]
        else:
            for i in range(steps):
                x = inputs[i % len(inputs)]
                t0 = time.perf_counter()
                fn(*x)
                times.append((time.perf_counter() - t0) * 1e3)
    q = np.percentile(times, [50, 90])
    return {"median_ms": float(q[0]), "p90_ms": float(q[1]), "compile_s": first_s}


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["paper", "cpu"], choices=sorted(CONFIGS))
    ap.add_argument(
        "--models", nargs="+", default=None, help=f"rows (default all: {list(ENTRIES)})"
    )
    ap.add_argument("--compile", default="both", choices=["both", "on", "off"])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--compile-timeout", type=float, default=300.0, help="seconds (0: none)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument(
        "--quick", action="store_true", help="10 steps after 3 warm-up steps, compile timeout 120 s"
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.warmup = 10, 3
        args.compile_timeout = min(args.compile_timeout or 120.0, 120.0)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    names = args.models or list(ENTRIES)
    unknown = sorted(set(names) - set(ENTRIES))
    if unknown:
        raise SystemExit(f"--models: unknown {unknown}; known {list(ENTRIES)}")
    modes = {"both": [False, True], "on": [True], "off": [False]}[args.compile]
    timer = "CUDA events" if device.type == "cuda" else "perf_counter"
    dev_name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor()
    print(
        f"device {device} ({dev_name or platform.machine()}), torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, {os.cpu_count()} CPUs, load avg "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}; batch 1, {args.steps} steps after "
        f"{args.warmup} warm-up; timer: {timer}"
    )
    rows: list[dict[str, Any]] = []
    for config in args.configs:
        for name in names:
            built = ENTRIES[name].build(config, device)
            for c in modes:
                r = measure(built, device, args.steps, args.warmup, c, args.compile_timeout)
                rows.append(
                    {"model": name, "config": config, "compile": c, "params": built.params, **r}
                )
            del built
    ref = {(r["config"], r["compile"]): r.get("median_ms") for r in rows if r["model"] == "frame"}
    head = (
        f"{'model':<14} {'config':<6} {'compile':<7} {'params':>11} {'median ms':>10} "
        f"{'p90 ms':>9} {'x frame':>8} {'compile s':>9}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        c = "on" if r["compile"] else "off"
        if "error" in r:
            print(f"{r['model']:<14} {r['config']:<6} {c:<7} {r['params']:>11,} {r['error']}")
            continue
        base = ref.get((r["config"], r["compile"]))
        ratio = f"{r['median_ms'] / base:.2f}" if base else "—"
        comp = f"{r['compile_s']:.1f}" if r["compile"] else "—"
        print(
            f"{r['model']:<14} {r['config']:<6} {c:<7} {r['params']:>11,} "
            f"{r['median_ms']:>10.2f} {r['p90_ms']:>9.2f} {ratio:>8} {comp:>9}"
        )
    print(
        "paper (RTX 3090): FRAME 2.68 ms/frame; baselines 6.87-14.36 ms. "
        "Ratios compare rows of this run only."
    )
    return rows


if __name__ == "__main__":
    main()
