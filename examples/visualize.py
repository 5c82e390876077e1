"""Predictions vs ground truth, drawn: both fisheye views and a 3D view, per test frame, plus an
animated GIF of a sequence, for one or more trained models.

::

    python examples/visualize.py --run outputs/refiner-frames-cpu/runs --data data/ablation-cpu \
        --out outputs/visualize --frames 12

``--run DIR`` (repeatable) takes ``DIR/checkpoints/last.pt`` or, when ``DIR`` holds several run
folders, every ``**/checkpoints/last.pt`` below it (one method/checkpoint each);
``--checkpoint [LABEL=]PATH`` (repeatable) names checkpoints directly. ``--sequence`` and
``--action`` pick what is drawn (default: the first test sequence of the first model's config,
its first action); ``--frames K`` frames evenly spaced over the action are drawn.

Each picture: the left and right fisheye images with the ground truth (side colours, filled =
visible, rings = occluded; :func:`egogeom.viz.sample.draw_view`) and the prediction (black
dashes, crosses), both projected through the batch's own egogeom cameras; and the 3D scene with
the floor and the frames L, R, M (ground-truth poses) and F (the floor frame of M)
(:func:`egogeom.viz.sample.draw_scene_3d`) with the prediction overlaid. Predictions are mapped to
the world with the ground-truth left camera pose, as the evaluation protocol does.

Every model is drawn on the same frames: frames are picked among those that every model predicts
(the last frame of one of its windows; a temporal model's first frames have no full window).

Outputs: ``OUT/<label>/frame_<NNNNN>.png`` per frame and ``OUT/<label>/<sequence>_<action>.gif``;
with several models also ``OUT/all/``: each frame's pictures of all models stacked, and a GIF.

For the same comparison interactively (a timeline over the whole action, in the browser), use
``egogeom view DATA --run DIR ...`` (docs/viewer.md).
"""

from __future__ import annotations

import argparse
import io
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from egogeom import se3
from egogeom.atomic import atomic_path, atomic_write_bytes
from egogeom.frames import floor_frame
from egogeom.io import actor_of, list_actions, list_sequences
from egogeom.io.dataset import collate
from egogeom.skeleton import get_joint_set
from egogeom.viz.sample import _pyplot, draw_scene_3d, draw_view, world_to_plot
from egogeom_models.data import build_dataset, jointset_name, model_needs
from egogeom_models.training.evaluate import camera_to_world, load_model, to_device

PRED_COLOUR = "black"


def _safe(label: str) -> str:
    """A label as a folder name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label)


def find_checkpoints(runs: Sequence[Path], checkpoints: Sequence[Path | str]) -> dict[str, Path]:
    """``label -> checkpoint`` for ``--run`` folders and ``--checkpoint`` files."""
    found: dict[str, Path] = {}
    for r in runs:
        r = Path(r)
        direct = r / "checkpoints" / "last.pt"
        paths = [direct] if direct.is_file() else sorted(r.glob("**/checkpoints/last.pt"))
        if not paths:
            raise FileNotFoundError(f"run: no checkpoints/last.pt under {r}")
        for p in paths:
            run_dir = p.parent.parent
            rel = (
                Path(r.parent.name, r.name) if p == direct else Path(r.name, run_dir.relative_to(r))
            )
            label = _safe(rel.as_posix().strip("/"))
            found[label if label not in found else f"{label}_{len(found)}"] = p
    for c in checkpoints:
        text, label = str(c), None
        if "=" in text and not Path(text).is_file():  # LABEL=PATH
            label, text = text.split("=", 1)
        c = Path(text)
        if not c.is_file():
            raise FileNotFoundError(f"checkpoint: {c} is not a file")
        found[label or _safe(f"{c.parent.parent.name}_{c.stem}")] = c
    return found


def window_ends(ds: Any, action: str) -> dict[int, int]:
    """``{frame: item index}`` of ``action``'s windows, keyed by each window's last frame (the
    frame a model predicts): models with other windows are compared on the same frames."""
    ends = {int(f[-1]): i for i in range(len(ds)) for _, a, f in [ds.locate(i)] if a == action}
    if not ends:
        raise ValueError(f"action: {action!r} has no windows in this dataset")
    return ends


def pick_frames(frames: Sequence[int], k: int) -> list[int]:
    """``k`` of ``frames`` evenly spaced (fewer if there are fewer), sorted."""
    f = sorted(frames)
    if not f:
        raise ValueError("frames: none to pick from (no frame every model can predict)")
    sel = np.unique(np.linspace(0, len(f) - 1, max(1, k)).round().astype(int))
    return [f[i] for i in sel]


def _bones(parents: Sequence[int]) -> list[tuple[int, int]]:
    return [(j, int(p)) for j, p in enumerate(parents) if p >= 0]


def _draw_pred_2d(ax: Any, uv: np.ndarray, ok: np.ndarray, parents: Sequence[int]) -> None:
    """Prediction in a view: ``uv (J, 2)``, ``ok (J,)`` (validly projected, inside the image)."""
    for j, p in _bones(parents):
        if ok[j] and ok[p]:
            ax.plot(uv[[j, p], 0], uv[[j, p], 1], color=PRED_COLOUR, lw=1.0, ls=(0, (3, 2)))
    ax.plot(uv[ok, 0], uv[ok, 1], "x", color=PRED_COLOUR, ms=4, mew=1.0)


def draw_frame(
    batch: Mapping[str, Any],
    pred_world: np.ndarray,
    b: int,
    names: Sequence[str],
    parents: Sequence[int],
    title: str,
) -> Any:
    """One figure for item ``b`` of a collated ``batch``; ``pred_world (B, J, 3)``."""
    plt = _pyplot()
    imgs = batch["images"][b, -1].permute(0, 2, 3, 1).cpu().numpy()  # (V, H, W, 3)
    cams = batch["cameras"]
    T_wc = batch["T_world_cam"][b, -1].to(torch.float64)  # (V, 4, 4)
    gt_w = batch["joints_world"][b, -1].to(torch.float64)
    pr_w = torch.as_tensor(pred_world[b], dtype=torch.float64)
    fig = plt.figure(figsize=(11.0, 3.9), dpi=110)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.0, 1.25), wspace=0.04)
    H, W = imgs.shape[1:3]
    for v, label in enumerate(("left", "right")):
        cam = cams[b, v].to(torch.float64)
        T_cw = se3.inverse(T_wc[v])
        uv_gt, ok_gt = cam.project(se3.transform_points(T_cw, gt_w))
        uv_pr, ok_pr = cam.project(se3.transform_points(T_cw, pr_w))
        ax = fig.add_subplot(grid[0, v])
        draw_view(
            ax,
            imgs[v],
            uv_gt.numpy(),
            batch["masks"][b, -1, v].cpu().numpy(),
            names,
            parents,
            title=f"{label} view",
            in_view=ok_gt.numpy(),
        )
        uvp = uv_pr.numpy()
        inside = (
            ok_pr.numpy()
            & np.isfinite(uvp).all(-1)
            & (uvp[:, 0] > -0.5)
            & (uvp[:, 0] < W - 0.5)
            & (uvp[:, 1] > -0.5)
            & (uvp[:, 1] < H - 0.5)
        )
        _draw_pred_2d(ax, uvp, inside, parents)
    ax3 = fig.add_subplot(grid[0, 2], projection="3d")
    T_wm = batch["T_world_middle"][b, -1].to(torch.float64)
    frames = {
        "L": T_wc[0].numpy(),
        "R": T_wc[1].numpy(),
        "M": T_wm.numpy(),
        "F": floor_frame(T_wm).numpy(),
    }
    draw_scene_3d(ax3, gt_w.numpy(), names, parents, frames)
    fig.suptitle(f"{title}: ground truth (colour) vs prediction (black, dashed)", fontsize=9)
    p = world_to_plot(pr_w.numpy())
    for j, q in _bones(parents):
        ax3.plot(p[[j, q], 0], p[[j, q], 1], p[[j, q], 2], color=PRED_COLOUR, lw=1.2, ls="--")
    return fig


def _fig_png(fig: Any) -> bytes:
    plt = _pyplot()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    return buf.getvalue()


def _gif(pngs: Sequence[Path], path: Path, ms: int) -> None:
    from PIL import Image

    ims = [Image.open(p).convert("P", palette=Image.Palette.ADAPTIVE) for p in pngs]
    with atomic_path(path, suffix=".gif") as tmp:
        ims[0].save(tmp, save_all=True, append_images=ims[1:], duration=ms, loop=0)


def model_dataset(
    model: nn.Module,
    cfg: Any,
    data_root: Path,
    sequence: str | None = None,
    action: str | None = None,
) -> tuple[Any, Any, str, str]:
    """``(dataset, data config, sequence, action)`` a model is drawn from: its run's data
    settings (window, image size, joints, cache) on both views of ``sequence`` (default: the
    first test sequence of ``cfg``) and ``action`` (default: its first)."""
    import dataclasses

    data = dataclasses.replace(cfg.data, root=Path(data_root))
    if tuple(data.views) != ("left", "right"):
        data = dataclasses.replace(data, views=("left", "right"))  # draw both views
    if sequence is None:
        seqs = list_sequences(data_root)
        test = [s for s in seqs if actor_of(s) in set(data.test_actors)]
        if not (test or seqs):
            raise ValueError(f"data: no sequences under {data_root}")
        sequence = (test or seqs)[0]
    if action is None:
        action = list_actions(data_root, sequence)[0]
    needs = model_needs(model)
    ds = build_dataset(data, [sequence], images=True, cached=needs.get("cached", False))
    return ds, data, sequence, action


@torch.no_grad()
def visualize_model(
    model: nn.Module,
    cfg: Any,
    data_root: Path,
    out: Path,
    *,
    sequence: str | None = None,
    action: str | None = None,
    frames: int = 8,
    at: Sequence[int] | None = None,
    label: str = "model",
    gif_ms: int = 200,
) -> dict[str, Any]:
    """Draws ``frames`` frames of ``sequence``/``action`` evenly spaced, or the frames ``at``
    (frame numbers), for one model (eval mode, CPU) whose run config is ``cfg`` (its ``data``
    settings: window, views, image size, joints); returns ``{"pngs": [...], "gif": path,
    "sequence", "action", "frames": frame numbers, "items": dataset indices}``."""
    ds, data, sequence, action = model_dataset(model, cfg, data_root, sequence, action)
    ends = window_ends(ds, action)
    wanted = pick_frames(ends, frames) if at is None else [int(f) for f in at]
    missing = [f for f in wanted if f not in ends]
    if missing:
        raise ValueError(f"at: frames {missing} are not the last frame of any window of {label}")
    picks = [ends[f] for f in wanted]
    js = get_joint_set(jointset_name(data.joints))
    names, parents = list(js.names), list(js.parents)
    model = model.eval()
    dest = Path(out) / _safe(label)
    dest.mkdir(parents=True, exist_ok=True)
    pngs: list[Path] = []
    for i in picks:
        batch = to_device(collate([ds[i]]), "cpu")
        if "images" not in getattr(model, "inputs", {"images"}):
            feed = {k: v for k, v in batch.items() if k != "images"}
        else:
            feed = batch
        if tuple(cfg.data.views) == ("left",):  # a monocular model sees the left view only
            feed = {**feed, "images": feed["images"][:, :, :1]} if "images" in feed else feed
        pred = camera_to_world(batch, model.predict_camera(feed, model(feed)))
        frame = int(batch["frames"][0, -1])
        fig = draw_frame(
            batch,
            pred.to(torch.float64).numpy(),
            0,
            names,
            parents,
            title=f"{label}: {sequence}/{action} frame {frame}",
        )
        path = dest / f"frame_{frame:05d}.png"
        atomic_write_bytes(path, _fig_png(fig))
        pngs.append(path)
    gif = dest / f"{sequence}_{action}.gif"
    _gif(pngs, gif, gif_ms)
    return {
        "pngs": pngs,
        "gif": gif,
        "sequence": sequence,
        "action": action,
        "frames": wanted,
        "items": picks,
    }


def stack_pictures(done: Mapping[str, Mapping[str, Any]], out: Path, gif_ms: int = 200) -> dict:
    """The methods' pictures of each frame stacked top to bottom (in ``done``'s order) into
    ``out/frame_<NNNNN>.png``, and their GIF; returns ``{"pngs", "gif"}``."""
    from PIL import Image

    first = next(iter(done.values()))
    out.mkdir(parents=True, exist_ok=True)
    pngs = []
    for k, f in enumerate(first["frames"]):
        ims = [Image.open(r["pngs"][k]).convert("RGB") for r in done.values()]
        sheet = Image.new("RGB", (max(i.width for i in ims), sum(i.height for i in ims)), "white")
        y = 0
        for im in ims:
            sheet.paste(im, (0, y))
            y += im.height
        path = out / f"frame_{f:05d}.png"
        with atomic_path(path, suffix=".png") as tmp:
            sheet.save(tmp, format="PNG", optimize=True)
        pngs.append(path)
    gif = out / f"{first['sequence']}_{first['action']}.gif"
    _gif(pngs, gif, gif_ms)
    return {"pngs": pngs, "gif": gif}


def run(
    checkpoints: Mapping[str, Path],
    data: Path,
    out: Path,
    sequence: str | None = None,
    action: str | None = None,
    frames: int = 8,
) -> dict[str, dict[str, Any]]:
    """Every checkpoint drawn on the same sequence, action and frames (the first model's default
    sequence and action; frames every model can predict, whatever its window); with several
    checkpoints also ``out/all``: each frame's pictures of every model stacked."""
    loaded = {label: load_model(ckpt, "cpu") for label, ckpt in checkpoints.items()}
    shared: set[int] | None = None
    for model, cfg in loaded.values():
        ds, _, sequence, action = model_dataset(model, cfg, data, sequence, action)
        ends = set(window_ends(ds, action))
        shared = ends if shared is None else shared & ends
    at = pick_frames(sorted(shared or ()), frames)
    done: dict[str, dict[str, Any]] = {}
    for label, (model, cfg) in loaded.items():
        done[label] = visualize_model(
            model, cfg, data, out, sequence=sequence, action=action, at=at, label=label
        )
        print(f"{label}: {len(done[label]['pngs'])} PNGs and {done[label]['gif']}", flush=True)
    if len(done) > 1:
        sheets = stack_pictures(done, Path(out) / "all")
        print(f"all: {len(sheets['pngs'])} stacked PNGs and {sheets['gif']}", flush=True)
    return done


def main(argv: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", type=Path, action="append", default=[], help="run folder")
    parser.add_argument(
        "--checkpoint", action="append", default=[], help="[LABEL=]PATH of a checkpoint"
    )
    parser.add_argument("--data", type=Path, required=True, help="dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--sequence", default=None)
    parser.add_argument("--action", default=None)
    parser.add_argument("--frames", type=int, default=8, help="frames drawn (evenly spaced)")
    args = parser.parse_args(argv)
    if not args.run and not args.checkpoint:
        parser.error("give at least one --run or --checkpoint")
    if args.frames < 1:
        parser.error("--frames: expected >= 1")
    ckpts = find_checkpoints(args.run, args.checkpoint)
    return run(ckpts, args.data, args.out, args.sequence, args.action, args.frames)


if __name__ == "__main__":
    main()
