"""Per-frame streaming latency of the pose models at batch 1 (CPU, or CUDA with CUDA events).

Usage: python benchmarks/bench_inference.py [--configs paper cpu] [--models frame egowholebody]
       [--compile both|on|off] [--steps 50] [--warmup 10] [--compile-timeout 300]
       [--device cpu|cuda] [--threads N] [--quick]

One row per (model, configuration, torch.compile on/off): median and p90 of the wall time of one
streaming step (one stereo frame and its tracked device pose in, one 3D pose out) after warm-up,
and the ratio of each row's median to the ``frame`` row of the same configuration and compile
setting, measured in the same run. Configurations:

* ``paper``: the paper's models (ResNet-50 trunk, 256 x 256 stereo; STF 8 layers x 512, T = 20);
* ``cpu``: the ``cpu`` presets (ResNet-18 width 24 at 96 x 96; STF 4 layers x 128, T = 20);
* ``tiny``: the ``tiny`` presets at 64 x 48 (CI; not in the default ``--configs``).

The models are untrained (latency does not depend on the weights). Every row times the model's
own streaming form (:func:`egogeom_models.models.streaming_step.streaming_step`), never a copy of
its forward: ``frame`` is :class:`~egogeom_models.models.StreamingFRAME` (backbone on both views +
STF over the ring buffer); the others are a
:class:`~egogeom_models.models.streaming_step.FrameStep` around the batched model.
``egowholebody`` is the monocular first stage of the same preset on the left image (its ResNet
front end, with the ``cpu`` preset's stride-4 skip head; the EgoWholeBody paper's model is
heavier). ``egoglass``, ``unrealego`` (heatmap networks + lifting autoencoder) and
``egoposeformer`` (frame L) are the baselines of Tab. "methods" with the models of
:func:`egogeom_models.config.baseline_experiment` at the same input size (one stereo frame per
step; the baselines keep no history). A compile that fails or exceeds ``--compile-timeout`` is
reported in its row instead of a time.

Before the timing, each row's first streamed poses (after a reset, eager or compiled) are
compared with the batched model's ``predict`` on the same frames (``max_abs_diff_m``; printed in
mm, flagged above 0.1 mm): a row whose step computes something else than its model shows it.

Later models add rows with :func:`register_entry` (name, builder); a builder returns a module, a
per-step input list and the batched model's outputs of the first steps (:func:`build_step` does
all three for a :class:`~egogeom_models.base.PoseModel`), and the benchmark does the rest.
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
from egogeom_models.base import PoseModel
from egogeom_models.config import baseline_experiment, experiment, stereo_experiment
from egogeom_models.models import FRAME, EgoWholeBody, FRAMEConfig
from egogeom_models.models.egoglass import EgoGlass
from egogeom_models.models.egoposeformer import EgoPoseFormer
from egogeom_models.models.streaming_step import streaming_step
from egogeom_models.models.unrealego import UnrealEgo

#: configuration name -> (preset, image size (W, H)).
CONFIGS: dict[str, tuple[str, tuple[int, int]]] = {
    "paper": ("paper", (256, 256)),
    "cpu": ("cpu", (96, 96)),
    "tiny": ("tiny", (64, 48)),  # CI-sized (examples/compare_methods.py --preset tiny)
}


@dataclasses.dataclass(frozen=True)
class Built:
    """What a builder returns: the step module, the inputs of each step (cycled), the parameter
    count and what the first steps must output."""

    module: nn.Module
    inputs: Sequence[tuple[Tensor, ...]]
    params: int
    #: the batched model's outputs of the first steps after a reset (empty: no check).
    reference: Sequence[Tensor] = ()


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
#: Steps of each row checked against the model's batched forward before timing.
CHECK_STEPS = 3


def batched_predictions(
    model: PoseModel, inputs: Sequence[tuple[Tensor, Tensor]], cams: KannalaBrandt, T: Tensor
) -> list[Tensor]:
    """``model.predict`` on the window of every stream step ``n`` (frames ``0..n``): what the
    streaming step must give at step ``n`` after a reset (FRAME keeps at most its window; the
    per-frame models read the last frame)."""
    out = []
    for n in range(len(inputs)):
        batch = {
            "images": torch.stack([img for img, _ in inputs[: n + 1]], 1),  # (1, n+1, 2, 3, H, W)
            "cameras": cams.unsqueeze(0),
            "T_world_middle_tracked": torch.stack([p for _, p in inputs[: n + 1]], 1),
            "T_middle_cam": T[None],
        }
        out.append(model.predict(batch))
    return out


def without_weight_files(cfg: Any) -> Any:
    """``cfg`` (a model config dataclass) with every ``weights`` / ``heatmap_weights`` file, at
    any depth, set to ``None``: the rows are untrained (latency does not depend on the weights)
    and read nothing from disk."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if f.name in ("weights", "heatmap_weights"):
            if value is not None:
                changes[f.name] = None
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            new = without_weight_files(value)
            if new is not value:
                changes[f.name] = new
    return dataclasses.replace(cfg, **changes) if changes else cfg


def build_step(model: PoseModel, size: tuple[int, int], device: torch.device) -> Built:
    """The row of ``model`` (untrained, eval mode): its own streaming form
    (:func:`~egogeom_models.models.streaming_step.streaming_step`) on the stream at ``size``."""
    model = model.to(device).eval()
    cams, T = rig(size, device)
    inputs = stream(32, size, device)
    step = streaming_step(model, cams, T).to(device).eval()
    reference = batched_predictions(model, inputs[:CHECK_STEPS], cams, T)
    return Built(step, inputs, _params(model), reference)


def build_frame(config: str, device: torch.device) -> Built:
    preset, size = CONFIGS[config]
    exp = stereo_experiment(preset)
    cfg = FRAMEConfig(backbone=exp.backbone.model, stf=exp.stf.model)
    return build_step(FRAME(without_weight_files(cfg)), size, device)


def build_egowholebody(config: str, device: torch.device) -> Built:
    preset, size = CONFIGS[config]
    cfg = without_weight_files(experiment(preset).backbone.model)
    return build_step(EgoWholeBody(cfg), size, device)


def _baseline(stage: str, cls: type[PoseModel]) -> Callable[[str, torch.device], Built]:
    def build(config: str, device: torch.device) -> Built:
        preset, _ = CONFIGS[config]
        run = baseline_experiment(preset)[stage]
        # The run's own input size (FRAME's, for every baseline).
        size = run.data.image_size
        assert size is not None
        return build_step(cls(without_weight_files(run.model)), size, device)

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


def check_against_batched(fn: Callable[..., Tensor], built: Built) -> float | None:
    """Largest ``|step output - batched output|`` (metres) over the first steps after a reset
    (the step's state is reset again afterwards); ``None`` when the row has no reference."""
    if not built.reference:
        return None
    reset = getattr(built.module, "reset", None)
    if callable(reset):
        reset()
    worst = 0.0
    for x, want in zip(built.inputs, built.reference, strict=False):
        worst = max(worst, float((fn(*x) - want).abs().max()))
    if callable(reset):
        reset()
    return worst


def measure(
    built: Built, device: torch.device, steps: int, warmup: int, compile_: bool, timeout: float
) -> dict[str, Any]:
    """Median/p90 latency (ms) of one step, the largest difference of its first outputs to the
    batched model's (``max_abs_diff_m``, :func:`check_against_batched`), or ``{"error": why}``."""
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
        diff = check_against_batched(fn, built)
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
    return {
        "median_ms": float(q[0]),
        "p90_ms": float(q[1]),
        "compile_s": first_s,
        "max_abs_diff_m": diff,
    }


#: A row whose streamed poses differ from the batched model's by more (metres) is flagged.
CHECK_TOL_M = 1e-4


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The printed table of :func:`main`'s rows (ratios to the ``frame`` row of the same
    configuration and compile setting; a streamed pose off the batched one is flagged)."""
    ref = {(r["config"], r["compile"]): r.get("median_ms") for r in rows if r["model"] == "frame"}
    head = (
        f"{'model':<14} {'config':<6} {'compile':<7} {'params':>11} {'median ms':>10} "
        f"{'p90 ms':>9} {'x frame':>8} {'compile s':>9} {'|d| batched':>12}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        c = "on" if r["compile"] else "off"
        if "error" in r:
            lines.append(
                f"{r['model']:<14} {r['config']:<6} {c:<7} {r['params']:>11,} {r['error']}"
            )
            continue
        base = ref.get((r["config"], r["compile"]))
        ratio = f"{r['median_ms'] / base:.2f}" if base else "—"
        comp = f"{r['compile_s']:.1f}" if r["compile"] else "—"
        d = r["max_abs_diff_m"]
        diff = "—" if d is None else f"{d * 1e3:.1e} mm" + (" MISMATCH" if d > CHECK_TOL_M else "")
        lines.append(
            f"{r['model']:<14} {r['config']:<6} {c:<7} {r['params']:>11,} "
            f"{r['median_ms']:>10.2f} {r['p90_ms']:>9.2f} {ratio:>8} {comp:>9} {diff:>12}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--configs",
        nargs="+",
        default=["paper", "cpu"],
        choices=sorted(CONFIGS),
        help="model sizes and image sizes (module docstring; default: paper cpu)",
    )
    ap.add_argument(
        "--models", nargs="+", default=None, help=f"rows (default all: {list(ENTRIES)})"
    )
    ap.add_argument(
        "--compile",
        default="both",
        choices=["both", "on", "off"],
        help="time the eager step, the torch.compile'd one, or both (default)",
    )
    ap.add_argument("--steps", type=int, default=50, help="timed steps per row")
    ap.add_argument("--warmup", type=int, default=10, help="untimed steps before the timing")
    ap.add_argument("--compile-timeout", type=float, default=300.0, help="seconds (0: none)")
    ap.add_argument(
        "--device",
        default="cuda" if torch.cuda.is_available() else "cpu",
        help="torch device (default: cuda when present)",
    )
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
    print(format_table(rows))
    print(
        "paper (RTX 3090): FRAME 2.68 ms/frame; baselines 6.87-14.36 ms. "
        "Ratios compare rows of this run only. |d| batched: the largest difference (mm) of the "
        f"first {CHECK_STEPS} streamed poses to the batched model's on the same frames."
    )
    return rows


if __name__ == "__main__":
    main()
