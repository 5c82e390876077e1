"""The monocular frame ablation of the FRAME paper (Tab. "monocular"), end to end.

A monocular first stage (EgoWholeBody-style, left camera only) predicts the joints in the left
camera frame; an MLP refiner re-expresses that prediction in the frame L (the camera), M (the
rig's middle) or F (the floor frame of the *tracked* device pose) and refines it there. Rows
``L+`` and ``F+`` (beyond the paper) also feed the refiner the relative pose of the other frame.

::

    python examples/monocular_frame_ablation.py --preset cpu --out outputs/ablation-cpu

Stages (each timed):

1. data: a synthetic dataset under ``--data`` (default ``data/ablation-<preset>``), generated or
   reused (the generator resumes an interrupted run and refuses a folder of another config);
2. split: the last two actors are the test actors, fixed by name; nothing is tuned on them;
3. cross-training caching of the first stage (k folds by actor + a final model on all training
   actors that predicts the test actors): every cached prediction comes from a model that never
   saw that frame's sequence;
4. refiners L, M, F, L+, F+: the same cached predictions, epochs and seeds for every row,
   repeated over ``--seeds`` seeds; plus the ``initial`` row (the first stage alone);
5. evaluation on the test actors with :class:`egogeom.metrics.Evaluator`.

Outputs in ``--out``: ``results.md`` (the table beside the paper's numbers), ``results.json``
(per row: per-seed values, mean, std, config, timings), ``per_joint_errors.png``, and the run
folders under ``runs/`` (configs, checkpoints with their training sequences, logs) and the cache
under ``cache/``. Rerunning the same command resumes: finished runs and caches are reused.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from egogeom.atomic import atomic_path, atomic_write_bytes
from egogeom.io import actor_of, list_sequences, split_by_actor
from egogeom.metrics import EvaluationResult
from egogeom.synth.generate import generate_dataset, get_preset
from egogeom_models.base import last_frame
from egogeom_models.caching import cross_train_cache
from egogeom_models.config import Experiment, experiment, to_dict
from egogeom_models.data import ResumableSampler, build_dataset, jointset_name, make_loader
from egogeom_models.models.refiner import RefinerConfig
from egogeom_models.training import evaluate, train

#: Paper Tab. "monocular" (MPJPE in mm); the paper gives no other column and no L+/F+ rows.
PAPER_MPJPE = {"L": 85.63, "M": 84.06, "F": 76.43}
#: The rows: name -> (frame, condition).
ROWS: dict[str, tuple[str, bool]] = {
    "L": ("L", False),
    "M": ("M", False),
    "F": ("F", False),
    "L+": ("L", True),
    "F+": ("F", True),
}
COLUMNS = (
    ("MPJPE", "mm"),
    ("PA-MPJPE", "mm"),
    ("3D-PCK", "%"),
    ("Jitter", "mm"),
    ("NPP", "%"),
    ("MPE", "mm"),
    ("FS", "cm/s"),
)


@dataclasses.dataclass(frozen=True)
class AblationPreset:
    """Dataset size and protocol of one preset.

    Attributes:
        synth: generator preset name; synth_overrides: its fields replaced (actors, frames, ...).
        n_test_actors: the last this many actors are the test actors.
        folds: k of cross-training caching.
        seeds: default number of refiner seeds.
        workers: generation processes.
    """

    synth: str
    synth_overrides: Mapping[str, Any]
    n_test_actors: int
    folds: int
    seeds: int
    workers: int


PRESETS: dict[str, AblationPreset] = {
    # CI: 5 actors x 2 actions x 30 frames at 64 px (300 frames); 3 training actors, k = 2.
    "tiny": AblationPreset("tiny", {"n_actors": 5, "actions": 2, "frames": (30, 30)}, 2, 2, 2, 1),
    # The demo, sized for <= ~16 min on 2 cores: 12 actors x 3 actions x ~100 frames at 96 px
    # (~3,600 frames; 10 training actors, 2 test actors).
    "cpu": AblationPreset(
        "small",
        {"n_actors": 12, "sessions": 1, "actions": 3, "frames": (90, 110), "resolution": 96},
        2,
        3,
        3,
        2,
    ),
    # The generator's paper preset (20 actors x 3 sessions x 5 actions, 256 px).
    "paper": AblationPreset("paper", {}, 2, 3, 3, 2),
}


class CachedInitial(nn.Module):
    """The first stage alone: returns the cached prediction ``initial_cam`` unchanged, so the
    ``initial`` row goes through exactly the same evaluation protocol as the refiners."""

    inputs: ClassVar[frozenset[str]] = frozenset({"initial_cam"})

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        return {"joints_cam": last_frame(batch["initial_cam"], "initial_cam")}

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"]


# ------------------------------------------------------------------------------------ helpers
def _atomic_write(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


def _stats(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and sample std (ddof=1; 0 for one value) of the finite values."""
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"values": list(values), "mean": None, "std": None}
    std = float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
    return {"values": list(values), "mean": float(np.mean(v)), "std": std}


def _pm(s: Mapping[str, Any], digits: int = 2) -> str:
    if s.get("mean") is None:
        return "—"
    if len(s["values"]) > 1:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"
    return f"{s['mean']:.{digits}f}"


def _log(msg: str) -> None:
    print(msg, flush=True)


# ------------------------------------------------------------------------------------- stages
def make_data(preset: AblationPreset, root: Path, progress: bool) -> dict[str, Any]:
    """Generates (or resumes/reuses) the dataset; returns the generator's report as a dict."""
    rep = generate_dataset(
        root,
        preset.synth,
        seed=0,
        workers=preset.workers,
        progress=progress,
        **dict(preset.synth_overrides),
    )
    return {
        "planned_actions": rep.n_planned,
        "reused_actions": rep.n_skipped,
        "generated_actions": rep.n_generated,
        "generated_frames": rep.frames,
        "seconds": rep.seconds,
        "config": get_preset(preset.synth, **dict(preset.synth_overrides)).to_dict(),
    }


def configure(name: str, data_root: Path, out: Path, test_actors: tuple[str, ...]) -> Experiment:
    """The preset's two stages pointed at the dataset, the test actors and ``out``."""
    exp = experiment(name)
    progress = name != "tiny"
    b, r = exp.backbone, exp.refiner
    b_data = dataclasses.replace(
        b.data,
        root=data_root,
        test_actors=test_actors,
        cache_root=out / "cache",
        cache_name="egowholebody",
    )
    r_data = dataclasses.replace(
        r.data,
        root=data_root,
        test_actors=test_actors,
        cache_root=out / "cache",
        cache_name="egowholebody",
    )
    b = dataclasses.replace(b, data=b_data, out=out / "runs" / "backbone", progress=progress)
    r = dataclasses.replace(r, data=r_data, out=out / "runs" / "refiner", progress=progress)
    return Experiment(b, r)


def evaluate_initial(r_cfg: Any, test_sequences: Sequence[str]) -> EvaluationResult:
    """The cached test predictions (the final first-stage model's) under the protocol."""
    ds = build_dataset(r_cfg.data, list(test_sequences), images=False, cached=True, cameras=False)
    loader = make_loader(ds, ResumableSampler(len(ds), shuffle=False), r_cfg.optim.eval_batch_size)
    res = evaluate(
        CachedInitial(), loader, jointset=jointset_name(r_cfg.data.joints), fps=r_cfg.data.fps
    )
    assert res is not None
    return res


def train_row(
    r_cfg: Any, row: str, seed: int, test_sequences: Sequence[str]
) -> tuple[EvaluationResult, float]:
    """One refiner (row, seed) trained on the training actors' cache, evaluated on the test
    actors; resumes a finished or interrupted run from its folder."""
    frame, condition = ROWS[row]
    model = dataclasses.replace(r_cfg.model, frame=frame, condition=condition)
    assert isinstance(model, RefinerConfig)
    cfg = dataclasses.replace(
        r_cfg, model=model, seed=seed, out=Path(r_cfg.out) / row / f"seed{seed}", resume=True
    )
    res = train(cfg, eval_sequences=list(test_sequences))
    assert res.eval is not None
    return res.eval, res.seconds


def plot_errors(results: Mapping[str, EvaluationResult], path: Path) -> None:
    """Per-part histograms (upper vs lower limbs) of the rows, and per-joint box plots of L and
    F, into one PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from egogeom.viz.plots import joint_error_boxplot, part_error_histogram

    fig, axes = plt.subplots(2, 2, figsize=(13, 8), constrained_layout=True)
    for ax, part in zip(axes[0], ("upper", "lower"), strict=True):
        part_error_histogram(
            {k: v for k, v in results.items() if k in ("initial", "L", "F")},
            parts=(part,),
            ax=ax,
            title=f"{part} body: joint error distribution",
        )
    for ax, row in zip(axes[1], ("L", "F"), strict=True):
        joint_error_boxplot(results[row], ax=ax, title=f"per-joint error, refined in {row}")
    lo = min(a.get_ylim()[0] for a in axes[1])
    hi = max(a.get_ylim()[1] for a in axes[1])
    for a in axes[1]:
        a.set_ylim(lo, hi)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)


def render_markdown(
    rows: Mapping[str, Mapping[str, Any]], meta: Mapping[str, Any], timings: Mapping[str, float]
) -> str:
    """``results.md``: the paper-style table, the upper/lower split and the run's facts."""
    head = (
        "| Refinement Frame | "
        + " | ".join(f"{k} ({u})" for k, u in COLUMNS)
        + " | Paper MPJPE (mm) |"
    )
    lines = [
        f"# Monocular frame ablation (preset `{meta['preset']}`)",
        "",
        f"Mean ± sample std over {meta['seeds']} refiner seeds "
        f"({', '.join(map(str, meta['seed_list']))}); "
        f"test actors {', '.join(meta['test_actors'])} ({meta['test_frames']} frames); "
        f"first stage trained once (seed 0), k = {meta['folds']} cross-training folds.",
        "",
        head,
        "|---|" + "---:|" * (len(COLUMNS) + 1),
    ]
    for name in ("initial", *ROWS):
        r = rows[name]
        label = "none (first stage)" if name == "initial" else name
        paper = f"{PAPER_MPJPE[name]:.2f}" if name in PAPER_MPJPE else "—"
        cells = [_pm(r["metrics"][k]) for k, _ in COLUMNS]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
    gt = meta["gt_reference"]
    lines.append(
        "| ground truth | — | — | — | "
        + " | ".join(
            "—" if gt.get(k) is None else f"{gt[k]:.2f}" for k in ("Jitter", "NPP", "MPE", "FS")
        )
        + " | — |"
    )
    lines += [
        "",
        "MPJPE by body part (mm):",
        "",
        "| Refinement Frame | upper | lower |",
        "|---|---:|---:|",
    ]
    for name in ("initial", *ROWS):
        p = rows[name]["per_part"]
        lines.append(f"| {name} | {_pm(p['upper'])} | {_pm(p['lower'])} |")
    lines += ["", "Stage timings (s):", "", "| stage | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    lines += ["", f"Command: `{meta['command']}`", f"Machine: {meta['machine']}", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- driver
def run(
    preset_name: str, out: Path, seeds: int | None = None, data: Path | None = None
) -> dict[str, Any]:
    """Runs the whole ablation; returns the ``results.json`` content."""
    if preset_name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {preset_name!r}")
    p = PRESETS[preset_name]
    n_seeds = p.seeds if seeds is None else int(seeds)
    if n_seeds < 1:
        raise ValueError(f"seeds: expected >= 1, got {n_seeds}")
    seed_list = list(range(n_seeds))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data_root = Path(data) if data is not None else Path("data") / f"ablation-{preset_name}"
    progress = preset_name != "tiny"
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    # 1. data
    t0 = time.perf_counter()
    _log(f"[1/5] data: {data_root} (synthetic preset {p.synth!r} {dict(p.synth_overrides)})")
    gen = make_data(p, data_root, progress)
    timings["data generation"] = time.perf_counter() - t0
    _log(
        f"      {gen['generated_actions']} actions generated ({gen['generated_frames']} frames), "
        f"{gen['reused_actions']} reused, {timings['data generation']:.1f} s"
    )

    # 2. split: the last actors by name; no tuning on them anywhere below
    actors = sorted({actor_of(s) for s in list_sequences(data_root)})
    test_actors = tuple(actors[-p.n_test_actors :])
    train_seqs, test_seqs = split_by_actor(data_root, test_actors)
    _log(f"[2/5] split: test actors {list(test_actors)}, {len(train_seqs)} training sequences")
    exp = configure(preset_name, data_root, out, test_actors)

    # 3. cross-training caching of the first stage
    t0 = time.perf_counter()
    _log(f"[3/5] cross-training caching: k = {p.folds} folds + final model")
    report = cross_train_cache(exp.backbone, k=p.folds)
    timings["cross-training caching"] = time.perf_counter() - t0
    for run_name, seen in report.trained_on.items():
        _log(f"      {run_name}: trained on {len(seen)} sequences")
    if set(report.test) != set(test_seqs) or any(
        set(seen) & set(test_seqs) for seen in report.trained_on.values()
    ):
        raise RuntimeError("caching: a first-stage run saw a test sequence")

    # 4. initial row + refiners
    t0 = time.perf_counter()
    results: dict[str, list[EvaluationResult]] = {
        "initial": [evaluate_initial(exp.refiner, test_seqs)]
    }
    timings["initial evaluation"] = time.perf_counter() - t0
    _log(f"[4/5] refiners {list(ROWS)} x seeds {seed_list}")
    row_seconds: dict[str, list[float]] = {}
    t0 = time.perf_counter()
    for row in ROWS:
        results[row], row_seconds[row] = [], []
        for seed in seed_list:
            res, sec = train_row(exp.refiner, row, seed, test_seqs)
            results[row].append(res)
            row_seconds[row].append(sec)
            _log(f"      {row:<2} seed {seed}: MPJPE {res['MPJPE']:.2f} mm ({sec:.1f} s)")
    timings["refiners (train + test evaluation)"] = time.perf_counter() - t0

    # 5. tables and files
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    for name, rs in results.items():
        rows[name] = {
            "seeds": [0] if name == "initial" else seed_list,
            "metrics": {k: _stats([r.metrics.get(k) for r in rs]) for k in (c for c, _ in COLUMNS)},
            "per_part": {
                part: _stats([r.per_part[part]["MPJPE"] for r in rs]) for part in ("upper", "lower")
            },
            "paper_MPJPE": PAPER_MPJPE.get(name),
            "seconds": [] if name == "initial" else row_seconds[name],
        }
        if name != "initial":
            frame, condition = ROWS[name]
            rows[name]["config"] = {
                **to_dict(exp.refiner),
                "model": {**to_dict(exp.refiner)["model"], "frame": frame, "condition": condition},
            }
    rows["initial"]["config"] = to_dict(exp.backbone)
    plot_errors(
        {"initial": results["initial"][0], "L": results["L"][0], "F": results["F"][0]},
        out / "per_joint_errors.png",
    )
    timings["tables and plot"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all

    meta = {
        "preset": preset_name,
        "seeds": n_seeds,
        "seed_list": seed_list,
        "test_actors": list(test_actors),
        "test_sequences": list(test_seqs),
        "train_sequences": list(train_seqs),
        "test_frames": results["initial"][0].num_frames,
        "folds": p.folds,
        "cache_runs": {k: sorted(v) for k, v in report.trained_on.items()},
        "data": {"root": str(data_root), **gen},
        "gt_reference": results["initial"][0].gt_reference,
        "command": " ".join(["python", *sys.argv]) if sys.argv and sys.argv[0] else "run()",
        "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, torch {torch.__version__}",
        "timings_s": timings,
    }
    doc = {**rows, "meta": meta}
    _atomic_write(
        out / "results.json", (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode()
    )
    md = render_markdown(rows, meta, timings)
    _atomic_write(out / "results.md", md.encode())
    _log("[5/5] results (test actors):\n")
    _log(md)
    _log(f"wrote {out / 'results.md'}, {out / 'results.json'}, {out / 'per_joint_errors.png'}")
    _log(f"total wall time {timings['total']:.1f} s ({timings['total'] / 60:.1f} min)")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--seeds", type=int, default=None, help="refiner seeds (default 3; tiny: 2)"
    )
    parser.add_argument(
        "--data", type=Path, default=None, help="dataset folder (default data/ablation-<preset>)"
    )
    args = parser.parse_args(argv)
    return run(args.preset, args.out, args.seeds, args.data)


if __name__ == "__main__":
    main()
