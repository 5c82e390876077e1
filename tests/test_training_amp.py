"""Mixed precision: bf16 and fp16 runs learn and resume bit for bit on CPU, the loss scaler
unscales before the norm and clipping, a skipped step holds the schedule, and the models' geometry
stays in float32 under autocast."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_frame_model_stf import window_batch
from test_models_refiner import _batch as refiner_batch
from test_training_support import MLP2D, mlp_config, toy_root

from egogeom import se3
from egogeom.io import FrameDataset, collate
from egogeom.keypoints import unproject_25d
from egogeom_models.base import left_camera, normalize_images
from egogeom_models.config import OptimConfig, TrainConfig, preset
from egogeom_models.models import (
    STF,
    EgoWholeBody,
    FrameBackbone,
    FrameBackboneConfig,
    Fusion,
    FusionConfig,
    Refiner,
    RefinerConfig,
    STFConfig,
)
from egogeom_models.nn import TrunkConfig
from egogeom_models.training import read_jsonl, train
from egogeom_models.training.amp import optimizer_step
from egogeom_models.training.checkpoint import load_checkpoint

BF16 = {"device_type": "cpu", "dtype": torch.bfloat16}


@pytest.fixture(scope="module")
def image_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toyimg"), n_actors=3, n_frames=8, images=True)


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toy"), n_actors=3, n_frames=24)


def _tiny(image_root: Path, out: Path, **kw: Any) -> TrainConfig:
    base = preset("tiny")
    data = dataclasses.replace(base.data, root=image_root, test_actors=("actor02",))
    optim = dataclasses.replace(base.optim, epochs=3)
    return dataclasses.replace(base, data=data, optim=optim, out=out, log_every=1, **kw)


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize("precision", ["bf16-mixed", "16-mixed"])
def test_mixed_precision_tiny_learns_and_resumes_bit_exactly(
    image_root: Path, tmp_path: Path, precision: str
) -> None:
    fp32 = train(_tiny(image_root, tmp_path / "fp32", max_steps=2))
    full = train(_tiny(image_root, tmp_path / "full", precision=precision))  # 3 epochs x 8 steps
    losses = [h["loss"] for h in full.history]
    assert len(losses) == 24 and np.isfinite(losses).all()
    assert np.mean(losses[-8:]) < np.mean(losses[:8])
    # autocast is on: the same first step, in reduced precision, differs from float32 ...
    assert losses[0] != fp32.history[0]["loss"]
    # ... by rounding only; and the logged norm is the unscaled one (65536 x without unscaling)
    assert losses[0] == pytest.approx(fp32.history[0]["loss"], rel=2e-2)
    assert full.history[0]["grad_norm"] == pytest.approx(fp32.history[0]["grad_norm"], rel=5e-2)
    # stopped mid-epoch 2 and resumed: the same steps and weights, bit for bit
    train(_tiny(image_root, tmp_path / "part", precision=precision, max_steps=11))
    rest = train(_tiny(image_root, tmp_path / "part", precision=precision, resume=True))
    assert [h["loss"] for h in rest.history] == losses[11:]
    assert _same_weights(rest.module, full.module)
    scaler = load_checkpoint(tmp_path / "part" / "checkpoints" / "last.pt")["scaler"]
    if precision == "16-mixed":
        # the scaler's state travels: 24 clean steps since the start, across the resume
        first = load_checkpoint(tmp_path / "part" / "checkpoints" / "epoch_001.pt")  # not resumed
        assert first["scaler"]["_growth_tracker"] == 8
        assert scaler["_growth_tracker"] == 24 and scaler["scale"] == 2.0**16
        train_recs = [
            r for r in read_jsonl(tmp_path / "full" / "log.jsonl") if r["kind"] == "train"
        ]
        assert all(r["grad_scale"] == 2.0**16 for r in train_recs)
    else:
        assert scaler is None  # bf16 needs no loss scaling


class _AmpMLP(MLP2D):
    """The test MLP, declared safe under autocast (it has no geometry)."""

    amp_safe = True


class _InfOnce(_AmpMLP):
    """Its first training loss is infinite: the scaler must skip that step."""

    def __init__(self) -> None:
        super().__init__()
        self.calls = 0

    def loss(self, batch, out):  # type: ignore[no-untyped-def]
        loss, parts = super().loss(batch, out)
        self.calls += 1
        return (loss * float("inf"), parts) if self.calls == 1 else (loss, parts)


def test_a_skipped_fp16_step_holds_the_onecycle_schedule(root: Path, tmp_path: Path) -> None:
    cfg = mlp_config(root, tmp_path / "r", max_steps=6, precision="16-mixed")
    optim = dataclasses.replace(cfg.optim, schedule="onecycle", pct_start=0.1)
    res = train(dataclasses.replace(cfg, optim=optim), model_factory=_InfOnce)
    recs = [r for r in read_jsonl(tmp_path / "r" / "log.jsonl") if r["kind"] == "train"]
    # torch's schedule over the run's 48 steps, stepped once per optimizer step taken
    p = torch.nn.Parameter(torch.zeros(1))
    ref_opt = torch.optim.AdamW([p], lr=optim.lr, betas=optim.betas)
    ref = torch.optim.lr_scheduler.OneCycleLR(ref_opt, optim.lr, total_steps=48, pct_start=0.1)
    expected = [ref.get_last_lr()[0]]  # step 1 was skipped: the schedule has not moved
    for _ in range(5):
        ref_opt.step()
        ref.step()
        expected.append(ref.get_last_lr()[0])
    assert [r["lr"] for r in recs] == expected
    assert recs[0]["grad_scale"] == 2.0**15 and recs[1]["grad_scale"] == 2.0**15  # halved once
    assert recs[0]["loss"] is None and res.global_step == 6  # inf, logged as null
    opt_state = load_checkpoint(tmp_path / "r" / "checkpoints" / "last.pt")["optimizer"]["state"]
    assert {float(s["step"]) for s in opt_state.values()} == {5.0}  # 6 batches, 5 steps


def test_optimizer_step_unscales_before_the_norm_and_clipping() -> None:
    torch.manual_seed(0)
    lin = torch.nn.Linear(5, 3)
    x, y = torch.randn(8, 5), torch.randn(8, 3)
    (lin(x) - y).square().mean().backward()
    ref = torch.linalg.vector_norm(torch.cat([p.grad.flatten() for p in lin.parameters()]))
    lin.zero_grad()
    opt = torch.optim.SGD(lin.parameters(), lr=0.0)  # lr 0: the weights stay, the grads remain
    scaler = torch.amp.GradScaler("cpu")  # scale 2^16: exact in float32
    loss = (lin(x) - y).square().mean()
    norm, stepped = optimizer_step(loss, lin.parameters(), opt, scaler, grad_clip=float(ref) / 4)
    assert stepped and torch.allclose(norm, ref, rtol=1e-6, atol=0)
    clipped = torch.linalg.vector_norm(torch.cat([p.grad.flatten() for p in lin.parameters()]))
    assert clipped == pytest.approx(float(ref) / 4, rel=1e-5)
    # inf gradients: no update, the scale halves
    w = lin.weight.detach().clone()
    opt = torch.optim.AdamW(lin.parameters(), lr=0.1)
    norm, stepped = optimizer_step(lin(x).sum() * float("inf"), lin.parameters(), opt, scaler, None)
    assert not stepped and not torch.isfinite(norm) and torch.equal(lin.weight, w)
    assert scaler.get_scale() == 2.0**15


def test_precision_is_checked(root: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="precision"):
        TrainConfig(precision="fp16")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="amp_safe"):  # the plain test MLP does not declare it
        train(mlp_config(root, tmp_path / "r", max_steps=1, precision="bf16-mixed"))
    with pytest.raises(ValueError, match="best_metric"):
        TrainConfig(best_metric="mpjpe")


def test_precision_is_part_of_the_run_identity(root: Path, tmp_path: Path) -> None:
    train(mlp_config(root, tmp_path / "r", max_steps=2), model_factory=_AmpMLP)
    cfg = mlp_config(root, tmp_path / "r", max_steps=4, resume=True, precision="bf16-mixed")
    with pytest.raises(ValueError, match=r"allow-changed-optim") as e:
        train(cfg, model_factory=_AmpMLP)
    assert "['precision']" in str(e.value)
    allowed = dataclasses.replace(cfg, allow_changed_optim=True)
    assert train(allowed, model_factory=_AmpMLP).global_step == 4


# ------------------------------------------------------------------ geometry under autocast
@pytest.fixture(scope="module")
def stereo_batch(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = toy_root(tmp_path_factory.mktemp("toy2"), n_actors=1, n_frames=4, images=True)
    ds = FrameDataset(root, views=("left", "right"), images=True, image_size=(64, 48))
    return collate([ds[i] for i in range(3)])


def test_egowholebody_unprojects_in_float32_under_autocast(stereo_batch: dict) -> None:
    torch.manual_seed(0)
    cfg = dataclasses.replace(preset("tiny").model, pose_branch=False)
    m = EgoWholeBody(cfg).eval()
    with torch.no_grad(), torch.autocast(**BF16):
        out = m(stereo_batch)
        careless = unproject_25d(  # the maps as the network gave them (bfloat16), unconverted
            left_camera(stereo_batch).to(torch.float32),
            out["heatmaps"].bfloat16(),
            out["depthmaps"].bfloat16(),
            m.unproject.soft_argmax.beta.bfloat16(),
        ).points
    assert out["joints_cam"].dtype == torch.float32 and out["heatmaps"].dtype == torch.float32
    with torch.no_grad():
        exact = unproject_25d(
            left_camera(stereo_batch).to(torch.float32),
            out["heatmaps"],
            out["depthmaps"],
            m.unproject.soft_argmax.beta,
        ).points
    assert torch.equal(out["joints_cam"], exact)
    assert not torch.equal(careless, exact)  # what the guard prevents


def test_frame_backbone_unprojects_in_float32_under_autocast(stereo_batch: dict) -> None:
    torch.manual_seed(0)
    trunk = TrunkConfig("resnet18", width=8, blocks=(1, 1, 1))
    m = FrameBackbone(FrameBackboneConfig(trunk=trunk, head_hidden=16)).eval()
    images = normalize_images(stereo_batch["images"][:, -1])
    cams = stereo_batch["cameras"].to(torch.float32)
    with torch.no_grad(), torch.autocast(**BF16):
        kp, heat, depth = m.keypoints(images, cams)
    assert heat.dtype == kp.points.dtype == torch.float32
    with torch.no_grad():
        exact = unproject_25d(cams, heat, depth, m.soft_argmax.beta).points
    assert torch.equal(kp.points, exact)


def _float32(batch: dict[str, Any]) -> dict[str, Any]:
    return {
        k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v
        for k, v in batch.items()
    }


@pytest.mark.parametrize(
    ("make", "batch", "geometry"),
    [
        (lambda: Fusion(FusionConfig(frame="F")), window_batch, ("T_frame_L", "views_frame")),
        (lambda: STF(STFConfig(window=8, dim=32, ff=32, heads=4, layers=1)), window_batch,
         ("T_floor_cam", "inputs_floor", "T_world_floor")),
        (lambda: Refiner(RefinerConfig(frame="F", hidden=(32, 32), residual=False)),
         lambda: refiner_batch(0), ("T_frame_L", "initial_frame")),
    ],
)  # fmt: skip
def test_refiners_keep_their_geometry_in_float32_under_autocast(make, batch, geometry) -> None:
    torch.manual_seed(0)
    m = make().eval()
    b = _float32(batch())
    with torch.no_grad():
        plain = m(b)
        with torch.autocast(**BF16):
            mixed = m(b)
    for k in geometry:  # the alignment does not depend on the network: bit for bit
        assert torch.equal(mixed[k], plain[k]), k
    for k, v in mixed.items():  # every output in float32 (the loss then runs in float32)
        assert v.dtype in (torch.float32, torch.bool), (k, v.dtype)
    # what the guard prevents: under autocast the same transform rounds to bfloat16 (then adds
    # the translation in float32)
    T = plain[geometry[0]]
    pts = torch.linspace(-1.5, 1.5, 12).reshape(4, 3).expand(*T.shape[:-2], 4, 3)
    with torch.autocast(**BF16):
        careless = se3.transform_points(T, pts)
    exact = se3.transform_points(T, pts)
    assert careless.dtype == torch.float32 and 1e-4 < (careless - exact).abs().max() < 2e-2


def test_optim_config_validates_the_onecycle_knobs() -> None:
    for bad in ({"pct_start": 0.0}, {"pct_start": 1.0}, {"div_factor": -1.0},
                {"final_div_factor": float("nan")}, {"cycle_momentum": 1},
                {"schedule": "linear"}):  # fmt: skip
        with pytest.raises(ValueError, match="optim"):
            OptimConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="warms up by itself"):
        OptimConfig(schedule="onecycle", warmup_steps=10)
