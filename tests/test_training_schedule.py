"""The OneCycle schedule is torch's, step for step (lr and AdamW's beta1), across a resume and a
longer resumed run; the logged gradient norm is the norm of the first step's gradients."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import torch
from test_training_support import MLP2D, MLP2DConfig, mlp_config, toy_root

from egogeom_models.data import ResumableSampler, build_dataset, make_loader, split_sequences
from egogeom_models.training import read_jsonl, train
from egogeom_models.training.loop import seed_everything


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return toy_root(tmp_path_factory.mktemp("toy"), n_actors=3, n_frames=24)


def _onecycle(root: Path, out: Path, **kw: Any):  # type: ignore[no-untyped-def]
    cfg = mlp_config(root, out, **kw)  # 24 steps per epoch
    optim = dataclasses.replace(cfg.optim, schedule="onecycle", pct_start=0.1)
    return dataclasses.replace(cfg, optim=optim)


def _torch_onecycle(lr: float, total: int, steps: int) -> list[tuple[float, float]]:
    """``(lr, beta1)`` after each of ``steps`` steps of torch's OneCycleLR on a dummy AdamW."""
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=lr, betas=(0.9, 0.999))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=total, pct_start=0.1)
    out = []
    for _ in range(steps):
        opt.step()
        sched.step()
        out.append((sched.get_last_lr()[0], opt.param_groups[0]["betas"][0]))
    return out


def _logged(out: Path) -> list[tuple[float, float]]:
    return [(r["lr"], r["beta1"]) for r in read_jsonl(out / "log.jsonl") if r["kind"] == "train"]


def test_onecycle_follows_torch_and_resumes_on_the_same_trajectory(
    root: Path, tmp_path: Path
) -> None:
    expected = _torch_onecycle(3e-3, 48, 48)
    full = train(_onecycle(root, tmp_path / "full"))  # 2 epochs
    assert _logged(tmp_path / "full") == expected
    lrs = [lr for lr, _ in expected]
    betas = [b for _, b in expected]
    assert max(lrs) == pytest.approx(3e-3, rel=1e-3) and lrs.index(max(lrs)) == 3  # 10 %: peak
    assert min(betas) == pytest.approx(0.85, rel=1e-3) and betas[-1] == pytest.approx(
        0.95, rel=1e-3
    )
    train(_onecycle(root, tmp_path / "part", max_steps=30))
    rest = train(_onecycle(root, tmp_path / "part", resume=True))
    assert _logged(tmp_path / "part") == expected
    assert [h["loss"] for h in rest.history] == [h["loss"] for h in full.history[30:]]


def test_onecycle_stretches_when_a_resumed_run_grows(root: Path, tmp_path: Path) -> None:
    train(_onecycle(root, tmp_path / "r", epochs=1))  # a 24-step cycle, run to its end
    train(_onecycle(root, tmp_path / "r", epochs=2, resume=True))
    logged = _logged(tmp_path / "r")
    assert logged[:24] == _torch_onecycle(3e-3, 24, 24)
    assert logged[24:] == _torch_onecycle(3e-3, 48, 48)[24:]  # the rest of a 48-step cycle


def test_logged_grad_norm_is_the_first_steps_gradient_norm(root: Path, tmp_path: Path) -> None:
    cfg = mlp_config(root, tmp_path / "r", max_steps=1)
    res = train(cfg)
    clipped = train(
        dataclasses.replace(
            cfg,
            out=tmp_path / "c",
            optim=dataclasses.replace(cfg.optim, grad_clip=1e-3),
        )
    )
    # the same step outside the loop: the model, the first batch and the dropout draw
    train_seqs = split_sequences(cfg.data)[0]
    ds = build_dataset(cfg.data, train_seqs, images=False, cameras=False, train=True)
    sampler = ResumableSampler(len(ds), seed=cfg.seed)
    batch = next(iter(make_loader(ds, sampler, 4, drop_last=True, seed=cfg.seed)))
    seed_everything(cfg.seed)
    model = MLP2D(MLP2DConfig())
    loss, _ = model.loss(batch, model(batch))
    loss.backward()
    norm = torch.linalg.vector_norm(torch.cat([p.grad.flatten() for p in model.parameters()]))
    assert res.history[0]["loss"] == float(loss.detach())
    assert res.history[0]["grad_norm"] == pytest.approx(float(norm), rel=1e-6)
    assert clipped.history[0]["grad_norm"] == res.history[0]["grad_norm"]  # before clipping
    (rec,) = [r for r in read_jsonl(tmp_path / "r" / "log.jsonl") if r["kind"] == "train"]
    assert rec["grad_norm"] == res.history[0]["grad_norm"]
