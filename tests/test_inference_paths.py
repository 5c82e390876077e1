"""Every preset the CLI offers (``train_presets()``): its model's inference paths give the batched
forward's predictions.

* Image models (first stages, the stereo backbone, the baselines): the streaming form
  (:func:`~egogeom_models.models.streaming_step.streaming_step`, one frame at a time, batch 1)
  and its ``torch.export`` program give, stream by stream, the rows of the batched ``predict`` on
  a two-frame window of two streams.
* The STF presets: FRAME (the same preset's stereo backbone + this STF) streamed frame by frame,
  eager and exported, gives the batched FRAME on the window ending at each step (warm-up and
  full windows).
* Second stages on cached predictions (refiner, fusion, STF): batch 1 gives the rows of batch 2,
  and they have no image step.

Weights are random with the zero-initialised layers (offset heads, read-outs, gates) filled too,
so no path can agree by returning a template. ``paper`` sizes run on 64 x 64 images (the same
code path; ``heatmap_size`` follows the images) and are ``slow``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from torch import Tensor

from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom.io import layout
from egogeom.io.toy import toy_rig
from egogeom_models.base import PoseModel
from egogeom_models.config import train_presets
from egogeom_models.models import FRAME, EgoWholeBody, FRAMEConfig, StreamingFRAME
from egogeom_models.models.streaming_step import FrameStep, streaming_step
from egogeom_models.nn.heads import SkipHeatmapDepthHead
from egogeom_models.registry import build_model

PRESETS = train_presets()
PAPER_SIZE = (64, 64)  # paper-size models on small images (multiples of 16, heatmaps of 16)
TOL = dict(atol=2e-5, rtol=1e-5)


def size_of(name: str) -> str:
    return name.split("-")[0]


def marks(name: str) -> list[pytest.MarkDecorator]:
    return [pytest.mark.slow] if size_of(name) == "paper" else []


def image_size(name: str) -> tuple[int, int]:
    if size_of(name) == "paper":
        return PAPER_SIZE
    size = PRESETS[name][1].data.image_size
    if size is None:  # a second stage: the images of its size's first stage
        size = PRESETS[size_of(name)][1].data.image_size
    assert size is not None
    return size


def build(cfg: object, size: tuple[int, int]) -> PoseModel:
    """The model of ``cfg`` at ``size`` (no stage-1 checkpoint), random and non-degenerate."""
    changes: dict[str, object] = {}
    if hasattr(cfg, "heatmap_weights"):
        changes["heatmap_weights"] = None
    if hasattr(cfg, "heatmap_size"):
        changes["heatmap_size"] = (size[0] // 4, size[1] // 4)
    torch.manual_seed(0)
    model = build_model(dataclasses.replace(cfg, **changes))  # type: ignore[type-var]
    with torch.no_grad():
        for p in model.parameters():
            if not p.any():  # deliberately zero-initialised: give it a value
                p.normal_(0.0, 0.05)
    # z-depths near 90 degrees amplify float32 rounding (the batched and the streamed convolution
    # sum in different orders) far past TOL; float64 compares the code paths, not the rounding.
    if getattr(getattr(cfg, "backbone", cfg), "depth_kind", None) == "z":
        model = model.double()
    return model.eval()


def rig(size: tuple[int, int]) -> tuple[KannalaBrandt, Tensor]:
    """A stereo fisheye rig at ``size``: cameras (batch (2,)) and ``T_middle_cam (2, 4, 4)``."""
    r = toy_rig(np.random.default_rng(0), *size)
    cams = KannalaBrandt.stack([r["cameras"][v] for v in layout.VIEWS], 0).to(torch.float32)
    T = torch.stack([torch.as_tensor(r["T_middle_cam"][v]) for v in layout.VIEWS])
    return cams, T.to(torch.float32)


def device_poses(B: int, n: int) -> Tensor:
    """``(B, n, 4, 4)`` a head walking and turning about up (y), a different walk per stream."""
    T = torch.eye(4).repeat(B, n, 1, 1)
    for b in range(B):
        for i in range(n):
            a = 0.3 * b + 0.05 * i
            T[b, i, 0, 0], T[b, i, 0, 2] = math.cos(a), math.sin(a)
            T[b, i, 2, 0], T[b, i, 2, 2] = -math.sin(a), math.cos(a)
            T[b, i, :3, 3] = torch.tensor([0.02 * i + b, 1.6, 0.03 * i])
    return T


def image_batch(size: tuple[int, int], B: int, n: int) -> dict:
    """A collated-like batch of ``B`` streams of ``n`` stereo frames on the rig at ``size``."""
    W, H = size
    cams, T_mc = rig(size)
    g = torch.Generator().manual_seed(1)
    return {
        "images": torch.randint(0, 256, (B, n, 2, 3, H, W), generator=g, dtype=torch.uint8),
        "cameras": type(cams).stack([cams] * B, 0),
        "T_world_middle_tracked": device_poses(B, n),
        "T_middle_cam": T_mc.expand(B, 2, 4, 4),
    }


def cached_batch(B: int, n: int, J: int = 15) -> dict:
    """Cached first-stage predictions (both views and the left one) of ``B`` streams."""
    _, T_mc = rig((64, 48))
    g = torch.Generator().manual_seed(2)
    views = torch.tensor([0.0, 0.6, 0.9]) + 0.3 * torch.randn(B, n, 2, J, 3, generator=g)
    return {
        "initial_views": views,
        "initial_cam": views[:, :, 0],
        "T_world_middle_tracked": device_poses(B, n),
        "T_middle_cam": T_mc.expand(B, 2, 4, 4),
    }


def reads_images(name: str) -> bool:
    return "images" in type(build(PRESETS[name][1].model, image_size(name))).inputs


IMAGE_PRESETS = [n for n in PRESETS if not n.endswith("-refiner")]
CACHED_PRESETS = [n for n in PRESETS if n.endswith("-refiner")]
STF_PRESETS = [n for n in PRESETS if n.endswith("-stf-refiner")]
# Export costs 2-5 s a model: the fast run exports one model of each kind (the heatmap and
# lifting stages share their forward) and the cpu first stage (its stride-4 skip head).
FAST_EXPORTS = {"tiny", "tiny-stereo", "tiny-egoglass-lifting", "tiny-unrealego-lifting", "cpu"}


def test_the_preset_families_are_all_covered() -> None:
    assert len(PRESETS) == 30  # 3 sizes x (2 monocular + 3 stereo + 5 baseline runs)
    assert sorted(IMAGE_PRESETS + CACHED_PRESETS) == sorted(PRESETS)
    # Every size of a run has the tiny size's model type: building the tiny ones classifies all.
    for n in PRESETS:
        tiny = "tiny" + n[len(size_of(n)) :]
        assert type(PRESETS[n][1].model) is type(PRESETS[tiny][1].model), n
    tiny = [n for n in PRESETS if size_of(n) == "tiny"]
    assert [reads_images(n) for n in tiny] == [n in IMAGE_PRESETS for n in tiny]


# ----------------------------------------------------------------------------- image models
def check_frame_step(name: str, export: bool) -> None:
    size = image_size(name)
    model = build(PRESETS[name][1].model, size)
    batch = image_batch(size, B=2, n=2)
    want = model.predict(batch)  # (2, J, 3): the last frame of each stream
    assert torch.isfinite(want).all() and not torch.allclose(want[0], want[1])
    cams, T_mc = rig(size)
    step = streaming_step(model, cams, T_mc).eval()
    assert isinstance(step, FrameStep)
    frames = [
        (batch["images"][b : b + 1, -1], batch["T_world_middle_tracked"][b : b + 1, -1])
        for b in range(2)
    ]
    with torch.no_grad():
        got = torch.cat([step(*f) for f in frames])
    torch.testing.assert_close(got, want, **TOL)
    if export:
        program = torch.export.export(step, frames[0]).module()
        with torch.no_grad():
            exported = torch.cat([program(*f) for f in frames])
        torch.testing.assert_close(exported, want, **TOL)


def image_cases() -> list:
    """(preset, export?): the fast run steps every tiny/cpu model and exports a few; every
    model's export runs in the slow set (``paper`` only there, stepped and exported)."""
    cases = []
    for n in IMAGE_PRESETS:
        if n in FAST_EXPORTS:
            cases.append(pytest.param(n, True, id=f"{n}-export"))
            continue
        if size_of(n) != "paper":
            cases.append(pytest.param(n, False, id=n))
        cases.append(pytest.param(n, True, marks=pytest.mark.slow, id=f"{n}-export"))
    return cases


@pytest.mark.parametrize(("name", "export"), image_cases())
def test_image_model_step_gives_the_batched_predictions(name: str, export: bool) -> None:
    check_frame_step(name, export)


def test_the_cpu_first_stage_streams_through_its_skip_head() -> None:
    """The ``cpu`` first stage's head is the stride-4 one with skips: its maps (24 x 24 at
    96 px) are what the step's model returns, and the step uses that very module."""
    size = image_size("cpu")
    model = build(PRESETS["cpu"][1].model, size)
    assert isinstance(model, EgoWholeBody) and isinstance(model.head, SkipHeatmapDepthHead)
    calls = []
    hook = model.head.register_forward_hook(lambda m, i, o: calls.append(o.heatmaps.shape))
    cams, T_mc = rig(size)
    batch = image_batch(size, B=1, n=1)
    with torch.no_grad():
        streaming_step(model, cams, T_mc)(
            batch["images"][:, 0], batch["T_world_middle_tracked"][:, 0]
        )
    hook.remove()
    assert calls == [(1, 1, 15, size[1] // 4, size[0] // 4)]


# ----------------------------------------------------------------------------- FRAME (STF)
def frame_model(name: str, size: tuple[int, int]) -> FRAME:
    stereo = PRESETS[f"{size_of(name)}-stereo"][1].model
    cfg = FRAMEConfig(backbone=stereo, stf=PRESETS[name][1].model)
    model = build(cfg, size)
    assert isinstance(model, FRAME)
    return model


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=[] if size_of(n) == "tiny" else pytest.mark.slow) for n in STF_PRESETS],
)
def test_streaming_frame_and_its_export_give_the_batched_frame(name: str) -> None:
    size = image_size(name)
    model = frame_model(name, size)
    W = model.config.stf.window
    n = W + 2
    batch = image_batch(size, B=1, n=n)
    cams, T_mc = rig(size)
    step = model.streaming(cams, T_mc).eval()
    assert isinstance(step, StreamingFRAME)
    frames = [(batch["images"][:, i], batch["T_world_middle_tracked"][:, i]) for i in range(n)]
    with torch.no_grad():
        streamed = [step(*f) for f in frames]
    step.reset()
    program = torch.export.export(step, frames[0]).module()
    with torch.no_grad():
        exported = [program(*f) for f in frames]
    checked = sorted({0, 1, 2, W - 1, W, W + 1})  # warm-up, first full window, past it
    for i in checked:
        lo = max(0, i - W + 1)
        window = {
            **batch,
            "images": batch["images"][:, lo : i + 1],
            "T_world_middle_tracked": batch["T_world_middle_tracked"][:, lo : i + 1],
        }
        want = model.predict(window)
        torch.testing.assert_close(streamed[i], want, **TOL)
        torch.testing.assert_close(exported[i], want, **TOL)
    assert not torch.allclose(streamed[0], streamed[-1])  # the stream moves


# ----------------------------------------------------------------------------- cached inputs
@pytest.mark.parametrize("name", [pytest.param(n, marks=marks(n)) for n in CACHED_PRESETS])
def test_second_stage_batch_one_gives_the_rows_of_batch_two(name: str) -> None:
    model = build(PRESETS[name][1].model, image_size(name))
    window = getattr(model.config, "window", 1)
    batch = cached_batch(B=2, n=window)
    want = model.predict(batch)
    assert want.shape == (2, 15, 3) and torch.isfinite(want).all()
    assert not torch.allclose(want[0], want[1])
    for b in range(2):
        one = {k: v[b : b + 1] for k, v in batch.items()}
        torch.testing.assert_close(model.predict(one), want[b : b + 1], **TOL)
    cams, T_mc = rig((64, 48))
    with pytest.raises(ValueError, match="reads images"):
        streaming_step(model, cams, T_mc)


def test_frame_step_errors() -> None:
    size = image_size("tiny")
    model = build(PRESETS["tiny"][1].model, size)
    cams, T_mc = rig(size)
    with pytest.raises(ValueError, match="cameras"):
        FrameStep(model, cams[0], T_mc)
    with pytest.raises(ValueError, match="T_device_cams"):
        FrameStep(model, cams, T_mc[:1])
    with pytest.raises(ValueError, match="batch_size"):
        FrameStep(model, cams, T_mc, batch_size=0)
    step = FrameStep(model, cams, T_mc, batch_size=3).double()
    assert step.cameras.dtype == torch.float64 and tuple(step.cameras.batch_shape) == (3, 2)
    assert step.T_middle_cam.shape == (3, 2, 4, 4)
