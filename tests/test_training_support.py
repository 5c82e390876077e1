"""Shared fixtures of the training tests: a tiny real learner (an MLP from the left view's 2D
joints to 3D joints in L, with dropout so that resume must restore the RNG) and toy datasets."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

from torch import Tensor, nn

from egogeom.io.toy import write_toy_dataset
from egogeom_models.base import PoseModel, target_left_cam
from egogeom_models.config import DataConfig, OptimConfig, TrainConfig
from egogeom_models.registry import register


@dataclasses.dataclass(frozen=True)
class MLP2DConfig:
    num_joints: int = 15
    hidden: int = 64
    dropout: float = 0.1


@register(MLP2DConfig, "test_mlp2d")
class MLP2D(PoseModel):
    """Left-view 2D joints (pixels / 64) -> joints in L; records the sequences it trained on."""

    inputs: ClassVar[frozenset[str]] = frozenset({"joints_2d"})

    def __init__(self, config: MLP2DConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or MLP2DConfig()
        j = cfg.num_joints
        self.net = nn.Sequential(
            nn.Linear(2 * j, cfg.hidden),
            nn.ReLU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden, 3 * j),
        )
        self.seen: set[str] = set()

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        x = batch["joints_2d"][:, -1, 0] / 64.0
        return {"joints_cam": self.net(x.flatten(1)).unflatten(1, (-1, 3))}

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        if self.training:
            self.seen.update(batch["sequence"])
        err = out["joints_cam"] - target_left_cam(batch)
        loss = err.square().mean()
        return loss, {"mse": float(loss.detach())}

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"]


def toy_root(tmp: Path, n_actors: int = 3, n_frames: int = 16, images: bool = False) -> Path:
    """A toy dataset with actors ``actor00`` ... (one sequence each, two actions)."""
    root = tmp / "data"
    write_toy_dataset(
        root,
        sequences=tuple(f"actor{i:02d}_seq1" for i in range(n_actors)),
        actions=("walk", "jump"),
        n_frames=n_frames,
        image_size=(64, 48) if images else None,
    )
    return root


def mlp_config(root: Path, out: Path, **kw: Any) -> TrainConfig:
    optim = OptimConfig(
        lr=3e-3, weight_decay=1e-4, epochs=kw.pop("epochs", 2), batch_size=kw.pop("batch_size", 4)
    )
    data = DataConfig(root=root, image_size=None, test_actors=kw.pop("test_actors", ("actor02",)))
    return TrainConfig(
        model=MLP2DConfig(),
        data=data,
        optim=optim,
        out=out,
        device="cpu",
        progress=False,
        num_threads=1,
        log_every=1,
        **kw,
    )


def test_mlp_follows_the_protocol(tmp_path: Path) -> None:
    from egogeom.io import FrameDataset, collate

    root = toy_root(tmp_path, n_actors=1, n_frames=4)
    batch = collate([FrameDataset(root, views=("left",))[i] for i in range(3)])
    m = MLP2D()
    out = m(batch)
    loss, parts = m.loss(batch, out)
    assert m.predict_camera(batch, out).shape == (3, 15, 3)
    assert loss.ndim == 0 and set(parts) == {"mse"}
    assert m.seen == {"actor00_seq1"}
