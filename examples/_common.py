"""What the table examples share: the synthetic dataset presets, the actor split, statistics over
seeds, the Markdown pieces, the result files and the command line.

``monocular_frame_ablation.py``, ``ablation_table.py``, ``compare_methods.py`` and
``refiner_frames.py`` all run on the same generated dataset (``data/ablation-<preset>``) with the
same test actors, so that their tables can be read side by side. Each imports this file as
``_common`` (the examples folder is put on ``sys.path`` by the example itself).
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
from collections.abc import Callable, Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.atomic import atomic_write_bytes
from egogeom.io import FrameReader, actor_of, list_sequences, num_windows, split_by_actor
from egogeom.metrics import EvaluationResult
from egogeom.synth.generate import generate_dataset
from egogeom.synth.presets import get_preset
from egogeom_models.config import to_dict
from egogeom_models.data import (
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
)
from egogeom_models.models.mean_pose import MeanPose
from egogeom_models.registry import config_to_dict
from egogeom_models.training import evaluate, train
from egogeom_models.training.loop import num_threads

#: The seven metrics of the paper's tables, in its order, with their units.
COLUMNS = (
    ("MPJPE", "mm"),
    ("PA-MPJPE", "mm"),
    ("3D-PCK", "%"),
    ("Jitter", "mm"),
    ("NPP", "%"),
    ("MPE", "mm"),
    ("FS", "cm/s"),
)
#: The ground-truth reference row has values for the temporal and floor metrics only.
GT_COLUMNS = ("Jitter", "NPP", "MPE", "FS")


@dataclasses.dataclass(frozen=True)
class DataPreset:
    """Dataset size and protocol of one preset.

    Attributes:
        synth: generator preset name; synth_overrides: its fields replaced (actors, frames, ...).
        n_test_actors: the last this many actors are the test actors.
        folds: k of cross-training caching.
        seeds: default number of seeds of the trained rows.
        workers: generation processes.
        jobs: training runs side by side (one process each, one thread each on the CPU
            presets): the cross-training folds, the refiners, the learning curve's points.
    """

    synth: str
    synth_overrides: Mapping[str, Any]
    n_test_actors: int
    folds: int
    seeds: int
    workers: int
    jobs: int = 1


PRESETS: dict[str, DataPreset] = {
    # CI: 5 actors x 2 actions x 30 frames at 64 px (300 frames); 3 training actors, k = 2.
    "tiny": DataPreset("tiny", {"n_actors": 5, "actions": 2, "frames": (30, 30)}, 2, 2, 2, 1),
    # The demo (about 19 min from a fresh clone on the 2-core machine, docs/results.md): 54 actors
    # (every one its own look and room) x 18 very short actions of 7-9 frames at 96 px (7,808
    # frames); 47 training actors, 7 test actors (1,012 frames); k = 2 folds; runs two at a
    # time. Many short actions: at about the same number of rendered frames, 18 actions of 9
    # frames gave the first stage 213 mm (0.62 of the mean pose) on validation actors against
    # 242 mm (0.69) for 9 of 17 and 290 mm (0.76) for 3 of 50: it generalizes from distinct
    # poses, and consecutive frames of one action are nearly the same pose. (60 actors took
    # 21.0 min: over the 20-minute budget.)
    "cpu": DataPreset(
        "small",
        {"n_actors": 54, "sessions": 1, "actions": 18, "frames": (7, 9), "resolution": 96},
        7,
        2,
        3,
        2,
        jobs=2,
    ),
    # The generator's paper preset (20 actors x 3 sessions x 5 actions, 256 px).
    "paper": DataPreset("paper", {}, 2, 3, 3, 2),
}


#: Data for the tables with a temporal model (the STF reads windows of 20 steps at 15 Hz, 39
#: stored frames): as :data:`PRESETS` but with the ``cpu`` preset's 3 actions of 45-55 frames.
TEMPORAL_PRESETS: dict[str, DataPreset] = {
    **PRESETS,
    "cpu": dataclasses.replace(
        PRESETS["cpu"],
        synth_overrides={
            "n_actors": 60, "sessions": 1, "actions": 3, "frames": (45, 55), "resolution": 96
        },
    ),
}  # fmt: skip


def log(msg: str) -> None:
    print(msg, flush=True)


def stats(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and sample std (ddof=1; 0 for one value) of the finite values."""
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    if not v:
        return {"values": list(values), "mean": None, "std": None}
    std = float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
    return {"values": list(values), "mean": float(np.mean(v)), "std": std}


def metric_stats(results: Sequence[Any]) -> dict[str, dict[str, Any]]:
    """:func:`stats` of every column over the seeds' :class:`EvaluationResult`s."""
    return {k: stats([r.metrics.get(k) for r in results]) for k, _ in COLUMNS}


def part_stats(results: Sequence[Any]) -> dict[str, dict[str, Any]]:
    """:func:`stats` of the upper- and lower-body MPJPE over the seeds."""
    return {p: stats([r.per_part[p]["MPJPE"] for r in results]) for p in ("upper", "lower")}


def pm(s: Mapping[str, Any], digits: int = 2) -> str:
    """``"mean ± std"`` of a :func:`stats` dict (the mean alone for one value, "—" for none)."""
    if s.get("mean") is None:
        return "—"
    if len(s["values"]) > 1:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"
    return f"{s['mean']:.{digits}f}"


def make_data(preset: DataPreset, root: Path, progress: bool) -> dict[str, Any]:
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


@dataclasses.dataclass
class Setup:
    """The first two stages of every example: the dataset and the actor split.

    Attributes:
        preset_name, preset: the data preset; seed_list: ``range(seeds)`` as a list.
        out, data_root: the output and dataset folders; data: :func:`make_data`'s report.
        test_actors: the last actors by name (nothing is tuned on them);
        train_sequences, test_sequences: the split of the dataset's sequences.
        timings: stage -> seconds (the example adds its stages); started: ``perf_counter``.
    """

    preset_name: str
    preset: DataPreset
    seed_list: list[int]
    out: Path
    data_root: Path
    data: dict[str, Any]
    test_actors: tuple[str, ...]
    train_sequences: list[str]
    test_sequences: list[str]
    timings: dict[str, float]
    started: float

    @property
    def progress(self) -> bool:
        """Progress bars except in CI's ``tiny`` runs."""
        return self.preset_name != "tiny"

    def meta(self, **extra: Any) -> dict[str, Any]:
        """The ``meta`` entry of ``results.json``: preset, seeds, split, data, command, machine,
        timings (with ``total`` set now), and ``extra``."""
        self.timings["total"] = time.perf_counter() - self.started
        argv = sys.argv
        return {
            "preset": self.preset_name,
            "seeds": len(self.seed_list),
            "seed_list": self.seed_list,
            "test_actors": list(self.test_actors),
            "test_sequences": list(self.test_sequences),
            "train_sequences": list(self.train_sequences),
            **extra,
            "data": {"root": str(self.data_root), **self.data},
            "command": " ".join(["python", *argv]) if argv and argv[0] else "run()",
            "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, torch {torch.__version__}",
            "timings_s": self.timings,
        }


def prepare(
    preset_name: str,
    out: Path,
    seeds: int | None,
    data: Path | None,
    stages: int,
    presets: Collection[str] = PRESETS,
    data_preset: DataPreset | None = None,
    data_name: str = "ablation",
) -> Setup:
    """Validates the arguments, generates or reuses the dataset (stage 1 of ``stages``) and
    splits it by actor (stage 2).

    ``presets`` are the example's own preset names (the valid ``preset_name``s); the data come
    from ``data_preset`` (default :data:`PRESETS` ``[preset_name]``, the shared dataset) into
    ``--data`` or ``data/<data_name>-<preset>``."""
    if preset_name not in presets:
        raise ValueError(f"preset: expected one of {sorted(presets)}, got {preset_name!r}")
    if data_preset is None and preset_name not in PRESETS:
        raise ValueError(
            f"preset {preset_name!r}: no shared dataset of that name (known: {sorted(PRESETS)});"
            " pass data_preset"
        )
    p = PRESETS[preset_name] if data_preset is None else data_preset
    n_seeds = p.seeds if seeds is None else int(seeds)
    if n_seeds < 1:
        raise ValueError(f"seeds: expected >= 1, got {n_seeds}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data_root = Path(data) if data is not None else Path("data") / f"{data_name}-{preset_name}"
    started = time.perf_counter()

    log(f"[1/{stages}] data: {data_root} (synthetic preset {p.synth!r} {dict(p.synth_overrides)})")
    gen = make_data(p, data_root, preset_name != "tiny")
    timings = {"data generation": time.perf_counter() - started}
    log(
        f"      {gen['generated_actions']} actions generated ({gen['generated_frames']} frames), "
        f"{gen['reused_actions']} reused, {timings['data generation']:.1f} s"
    )

    actors = sorted({actor_of(s) for s in list_sequences(data_root)})
    test_actors = tuple(actors[-p.n_test_actors :])
    train_seqs, test_seqs = split_by_actor(data_root, test_actors)
    log(
        f"[2/{stages}] split: test actors {list(test_actors)}, {len(train_seqs)} training sequences"
    )
    return Setup(
        preset_name,
        p,
        list(range(n_seeds)),
        out,
        data_root,
        gen,
        test_actors,
        list(train_seqs),
        list(test_seqs),
        timings,
        started,
    )


def evaluate_on(model: Any, cfg: Any, test_sequences: Sequence[str]) -> EvaluationResult:
    """``model`` scored on ``test_sequences`` read with ``cfg.data`` (what the model needs),
    in ``cfg.optim.eval_batch_size`` batches, on ``cfg.num_threads`` threads."""
    ds = build_dataset(cfg.data, list(test_sequences), **model_needs(model))
    loader = make_loader(ds, ResumableSampler(len(ds), shuffle=False), cfg.optim.eval_batch_size)
    with num_threads(cfg.num_threads):
        res = evaluate(model, loader, jointset=jointset_name(cfg.data.joints), fps=cfg.data.fps)
    if res is None:
        raise RuntimeError(f"evaluation: no test window in {list(test_sequences)}")
    return res


def mean_pose_label(frame: str) -> str:
    """The results key and table label of a mean-pose row: ``"mean pose (L)"``."""
    return f"mean pose ({frame})"


def mean_pose_rows(
    cfg: Any,
    train_sequences: Sequence[str],
    test_sequences: Sequence[str],
    frames: Sequence[str] = ("L", "F"),
) -> tuple[dict[str, dict[str, Any]], dict[str, EvaluationResult]]:
    """The no-image rows of a table: a :class:`egogeom_models.models.MeanPose` per frame,
    fitted on every stored frame of ``train_sequences`` (read with ``cfg.data``'s joints and
    views, no images) and scored by :func:`evaluate_on` on ``test_sequences`` read with
    ``cfg.data``: the same windows, hence the same test frames, as the table's rows scored with
    ``cfg``. F takes ``up`` and ``floor_height`` from ``cfg.model`` where it has them (the
    learners' F).

    Returns:
        ``(rows, results)`` keyed by :func:`mean_pose_label`: the ``results.json`` rows (label,
        frame, metrics and per-part stats of the single deterministic evaluation, the fitted
        mean, the sequences it was fitted on, configs) and the :class:`EvaluationResult`s.
    """
    seen, test = list(train_sequences), list(test_sequences)
    if not seen:
        raise ValueError("mean pose: no training sequence")
    leak = sorted(set(seen) & set(test))
    if leak:
        raise ValueError(f"mean pose: sequences {leak} are in both the training and test splits")
    train_ds = build_dataset(cfg.data, seen, images=False, cameras=False)
    geometry = {k: getattr(cfg.model, k) for k in ("up", "floor_height") if hasattr(cfg.model, k)}
    data = to_dict(cfg)["data"]
    rows: dict[str, dict[str, Any]] = {}
    results: dict[str, EvaluationResult] = {}
    for frame in frames:
        key = mean_pose_label(frame)
        model = MeanPose.from_dataset(train_ds, frame, **geometry)
        res = evaluate_on(model.eval(), cfg, test)
        results[key] = res
        rows[key] = {
            "label": key,
            "frame": frame,
            "seeds": [],
            "metrics": metric_stats([res]),
            "per_part": part_stats([res]),
            "paper_MPJPE": None,
            "seconds": [],
            "fitted_on": sorted({s for s, _ in model.fitted_on}),
            "fit_frames": int(model.num_frames),
            "mean_joints_m": model.mean_frame.tolist(),
            "config": {"model": config_to_dict(model.config), "data": data},
        }
    return rows, results


def mean_pose_line(row: Mapping[str, Any], lead: Sequence[str] = (), trailing: int = 0) -> str:
    """A mean-pose row of a :data:`COLUMNS` table: label, ``lead`` cells, the seven metrics,
    ``trailing`` empty cells."""
    cells = [row["label"], *lead, *(pm(row["metrics"][k]) for k, _ in COLUMNS)]
    return "| " + " | ".join(cells + ["—"] * trailing) + " |"


def mean_pose_note(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """The sentence under a table that says what its mean-pose rows are."""
    if not rows:
        return ""
    n = next(iter(rows.values()))["fit_frames"]
    names = ", ".join(f"`{k}`" for k in rows)
    return (
        f"Rows {names}: no images, no parameters: the mean of the training actors' joints over "
        f"all their {n} frames, taken in L (predicted as that constant) or in the floor frame F "
        "of the tracked device pose (predicted in F and mapped back to L through each test "
        "frame's tracked pose); deterministic, one evaluation on the same test frames."
    )


def mpjpe_ratio(num: Mapping[str, Any], den: Mapping[str, Any]) -> float | None:
    """``MPJPE(num) / MPJPE(den)`` of two rows' mean MPJPE (``None`` when either is missing)."""
    a, b = num["metrics"]["MPJPE"].get("mean"), den["metrics"]["MPJPE"].get("mean")
    if a is None or b is None or b <= 0:
        return None
    return float(a) / float(b)


def gt_row(gt: Mapping[str, float | None], trailing: int = 0) -> str:
    """The ground-truth reference row of a :data:`COLUMNS` table (``trailing`` empty cells)."""
    cells = ["—"] * (len(COLUMNS) - len(GT_COLUMNS))
    cells += ["—" if gt.get(k) is None else f"{gt[k]:.2f}" for k in GT_COLUMNS]
    return "| ground truth | " + " | ".join(cells + ["—"] * trailing) + " |"


def part_table(
    label: str, rows: Mapping[str, Mapping[str, Any]], names: Sequence[str]
) -> list[str]:
    """Markdown lines of the upper/lower-body MPJPE of ``rows[name]["per_part"]``."""
    lines = ["MPJPE by body part (mm):", "", f"| {label} | upper | lower |", "|---|---:|---:|"]
    for n in names:
        p = rows[n]["per_part"]
        lines.append(f"| {n} | {pm(p['upper'])} | {pm(p['lower'])} |")
    return lines


def footer(meta: Mapping[str, Any]) -> list[str]:
    """Markdown lines of the stage timings, the command and the machine."""
    lines = ["Stage timings (s):", "", "| stage | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in meta["timings_s"].items()]
    return [*lines, "", f"Command: `{meta['command']}`", f"Machine: {meta['machine']}", ""]


def write_results(out: Path, doc: Mapping[str, Any], markdown: str) -> None:
    """``results.json`` (strict JSON) and ``results.md`` in ``out``, each written atomically."""
    body = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    atomic_write_bytes(Path(out) / "results.json", body.encode())
    atomic_write_bytes(Path(out) / "results.md", markdown.encode())


def main(
    doc: str | None,
    run: Callable[..., dict[str, Any]],
    argv: Sequence[str] | None,
    presets: Collection[str] = PRESETS,
    seeds_help: str = "seeds (default 3; tiny: 2)",
    flags: Mapping[str, str] | None = None,
    options: Mapping[str, tuple[Callable[[str], Any], str]] | None = None,
) -> dict[str, Any]:
    """The examples' command line: ``--preset``, ``--out``, ``--seeds``, ``--data``, the
    example's own boolean ``flags`` (``{"--name": help}``, passed as ``name=True|False``) and
    valued ``options`` (``{"--name": (type, help)}``, default ``None``); calls
    ``run(preset, out, seeds, data, **flags, **options)``."""
    parser = argparse.ArgumentParser(
        description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", choices=sorted(presets), default="cpu")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seeds", type=int, default=None, help=seeds_help)
    parser.add_argument(
        "--data", type=Path, default=None, help="dataset folder (default data/ablation-<preset>)"
    )
    for flag, text in (flags or {}).items():
        parser.add_argument(flag, action="store_true", help=text)
    for option, (kind, text) in (options or {}).items():
        parser.add_argument(option, type=kind, default=None, help=text)
    args = vars(parser.parse_args(argv))
    fixed = [args.pop(k) for k in ("preset", "out", "seeds", "data")]
    return run(*fixed, **args)


def count_windows(cfg: Any, sequences: Sequence[str], train: bool = False) -> int:
    """Windows of ``sequences`` under ``cfg.data`` (window, undersample, stride), without reading
    any image: the items of an evaluation epoch, or with ``train`` those of a training epoch
    (with ``data.mirror_right`` the training set holds every window twice: the left view and
    the right view mirrored)."""
    reader = FrameReader(cfg.data.root)
    d = cfg.data
    n = sum(
        num_windows(reader.n_frames(s, a), d.window, d.undersample, d.stride)
        for s in sequences
        for a in reader.actions(s)
    )
    return 2 * n if train and getattr(d, "mirror_right", False) else n


def run_parallel(fn: Callable[[Any], Any], jobs: Sequence[Any], n_jobs: int) -> list[Any]:
    """``[fn(j) for j in jobs]``, ``n_jobs`` at a time in spawned processes (``fn`` and the
    jobs picklable: a module-level function and plain configs); results in the order of
    ``jobs``. A job's error is raised here after the running ones finish."""
    if not isinstance(n_jobs, int) or isinstance(n_jobs, bool) or n_jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {n_jobs!r}")
    if n_jobs == 1 or len(jobs) < 2:
        return [fn(j) for j in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=n_jobs, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(fn, jobs))


def train_and_evaluate(job: tuple[Any, Sequence[str], Sequence[str]]) -> tuple[Any, float]:
    """``(cfg, train_sequences, test_sequences)`` -> (the test :class:`EvaluationResult`,
    seconds): one resumable run, as :func:`run_parallel` hands it to a process."""
    cfg, seen, test = job
    res = train(cfg, train_sequences=list(seen), eval_sequences=list(test))
    if res.eval is None:
        raise RuntimeError(f"{cfg.out}: no test window in {list(test)}")
    return res.eval, res.seconds
