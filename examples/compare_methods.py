"""Tab. "methods" of the FRAME paper: EgoGlass, UnrealEgo, EgoPoseFormer-style and FRAME on the
same data, split, epoch budget and seeds, with the seven metrics and the inference latency.

::

    python examples/compare_methods.py --preset cpu --out outputs/methods-cpu

Stages:

1. data: the monocular example's synthetic dataset (``data/ablation-<preset>``, generated once
   and shared with ``examples/ablation_table.py``);
2. split: the last actors are the test actors, fixed by name (nothing is tuned on them);
3. FRAME: the "Ours (STF)" row of ``examples/ablation_table.py`` through its own functions (the
   stereo backbone with cross-training caching, then the STF per seed). Its run folders are
   ``<out>/runs/backbones/...`` and ``<out>/runs/rows/...``: with ``--out`` the ablation's folder
   the finished runs are reused, not retrained;
4. baselines per seed (:func:`egogeom_models.config.baseline_experiment`, the stereo backbone's
   data and optimizer): EgoGlass and UnrealEgo in their papers' two stages (heatmaps, then the
   lifter on the frozen heatmap network), EgoPoseFormer-style in frame L (as the paper adapted it);
   each trained on the training actors only;
5. evaluation on the test actors with :class:`egogeom.metrics.Evaluator` on the STF's windows
   (every method scored on exactly the same frames: each window's last frame);
6. latency: one streaming step at batch 1 per method with ``benchmarks/bench_inference.py``'s
   builders and timer, in this run, ratios to FRAME.

Outputs in ``--out``: ``results.md`` and ``results.json`` (written atomically), run folders under
``runs/``. Rerunning the same command resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import platform
import runpy
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from egogeom.io import actor_of, list_sequences, split_by_actor
from egogeom.metrics import EvaluationResult
from egogeom_models.caching import cross_train_cache
from egogeom_models.config import TrainConfig, baseline_experiment, stereo_experiment, to_dict
from egogeom_models.data import (
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
)
from egogeom_models.models.fusion import ABLATION_ROWS
from egogeom_models.training import evaluate, train
from egogeom_models.training.evaluate import load_model
from egogeom_models.training.loop import num_threads

_HERE = Path(__file__).resolve().parent


def _load(name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, _HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


ABL = _load("ablation_table")
MONO = ABL.MONO
PRESETS = MONO.PRESETS
COLUMNS = MONO.COLUMNS
BENCH = runpy.run_path(str(_HERE.parent / "benchmarks" / "bench_inference.py"))

#: The rows: key -> (label, the paper's MPJPE in mm, benchmark row).
METHODS: dict[str, tuple[str, float, str]] = {
    "egoglass": ("EgoGlass", 105.56, "egoglass"),
    "unrealego": ("UnrealEgo", 104.81, "unrealego"),
    "egoposeformer": ("EgoPoseFormer-style (L)", 69.18, "egoposeformer"),
    "frame": ("FRAME (STF)", 47.53, "frame"),
}
STF_ROW = next(r for r in ABLATION_ROWS if r.label == "Ours (STF)")


def _log(msg: str) -> None:
    print(msg, flush=True)


def scored_data(cfg: TrainConfig, window: int, undersample: int) -> TrainConfig:
    """``cfg`` read on the STF's windows (the model sees the last frame of each)."""
    return dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, window=window, undersample=undersample)
    )


def evaluate_run(cfg: TrainConfig, checkpoint: Path, test_seqs: Sequence[str]) -> EvaluationResult:
    """A trained run's checkpoint on the test sequences read with ``cfg.data``."""
    model, _ = load_model(checkpoint)
    ds = build_dataset(cfg.data, list(test_seqs), **model_needs(model))
    loader = make_loader(ds, ResumableSampler(len(ds), shuffle=False), cfg.optim.eval_batch_size)
    with num_threads(cfg.num_threads):
        res = evaluate(model, loader, jointset=jointset_name(cfg.data.joints), fps=cfg.data.fps)
    assert res is not None
    return res


def baseline_runs(
    name: str, data_root: Path, out: Path, test: tuple[str, ...], seed: int
) -> dict[str, TrainConfig]:
    """The baselines' runs of one seed, pointed at the data, test actors and ``out``."""
    cfgs = baseline_experiment(name, out=out / "runs" / "baselines" / f"seed{seed}")
    res = {}
    for stage, cfg in cfgs.items():
        data = dataclasses.replace(cfg.data, root=data_root, test_actors=test)
        res[stage] = dataclasses.replace(
            cfg, data=data, seed=seed, resume=True, progress=name != "tiny"
        )
    return res


def latency(preset: str, steps: int, warmup: int) -> dict[str, dict[str, Any]]:
    """Batch-1 streaming latency (ms) of each method's model at the preset's input size."""
    dev = torch.device("cpu")
    rows = {}
    for key, (_, _, entry) in METHODS.items():
        built = BENCH["ENTRIES"][entry].build(preset, dev)
        rows[key] = {
            "params": built.params,
            **BENCH["measure"](built, dev, steps, warmup, False, 0),
        }
    return rows


def render_markdown(rows: Mapping[str, Mapping[str, Any]], meta: Mapping[str, Any]) -> str:
    head = ["method", *(f"{k} ({u})" for k, u in COLUMNS), "ms", "x FRAME", "paper MPJPE"]
    lines = [
        f"# Methods ({meta['preset']} preset, {meta['seeds']} seed(s), test actors "
        f"{', '.join(meta['test_actors'])}, {meta['test_frames']} test frames)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    ref = rows["frame"]["latency"].get("median_ms")
    for r in rows.values():
        lat = r["latency"].get("median_ms")
        cells = [r["label"], *(MONO._pm(r["metrics"][k]) for k, _ in COLUMNS)]
        cells += [f"{lat:.2f}" if lat else "—", f"{lat / ref:.2f}" if lat and ref else "—"]
        cells.append(f"{r['paper_MPJPE']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Latency: CPU, batch 1, median of {meta['latency_steps']} streaming steps, "
        f"{meta['machine']} (the paper's are RTX 3090). Paper values: the paper's data and "
        "models, not comparable in absolute terms; compare the order of the rows.",
        "",
    ]
    return "\n".join(lines)


def run(
    preset_name: str, out: Path, seeds: int | None = None, data: Path | None = None
) -> dict[str, Any]:
    """Runs the comparison; returns the ``results.json`` content."""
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
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    t0 = time.perf_counter()
    _log(f"[1/6] data: {data_root}")
    gen = MONO.make_data(p, data_root, preset_name != "tiny")
    timings["data generation"] = time.perf_counter() - t0

    actors = sorted({actor_of(s) for s in list_sequences(data_root)})
    test = tuple(actors[-p.n_test_actors :])
    train_seqs, test_seqs = split_by_actor(data_root, test)
    _log(f"[2/6] split: test actors {list(test)}, {len(train_seqs)} training sequences")
    stf_data = stereo_experiment(preset_name).stf.data
    win, und = stf_data.window, stf_data.undersample

    # 3. FRAME: the ablation's STF row, its functions and run folders
    t0 = time.perf_counter()
    key = ABL.backbone_key(STF_ROW)
    bb = ABL.backbone_configs(preset_name, data_root, out, test)[key]
    _log(f"[3/6] FRAME: {key} cross-training caching (k = {p.folds}), then the STF per seed")
    report = cross_train_cache(bb, k=p.folds)
    trained_on = {k: sorted(v) for k, v in report.trained_on.items()}
    stf_cfg = ABL.second_stage_config(preset_name, STF_ROW, data_root, out, test, key)
    results: dict[str, list[EvaluationResult]] = {k: [] for k in METHODS}
    configs: dict[str, dict[str, Any]] = {k: {} for k in METHODS}
    for seed in seed_list:
        cfg = dataclasses.replace(stf_cfg, seed=seed, out=Path(stf_cfg.out) / f"seed{seed}")
        res = train(dataclasses.replace(cfg, resume=True), eval_sequences=list(test_seqs))
        assert res.eval is not None
        results["frame"].append(res.eval)
        trained_on[f"frame-stf-seed{seed}"] = sorted(train_seqs)
    configs["frame"] = {"backbone": to_dict(bb), "stf": to_dict(stf_cfg)}
    timings["FRAME"] = time.perf_counter() - t0

    # 4-5. baselines, each seed on the training actors, scored on the STF's windows
    for seed in seed_list:
        runs = baseline_runs(preset_name, data_root, out, test, seed)
        for stage, cfg in runs.items():
            t0 = time.perf_counter()
            _log(f"[4/6] {stage} seed {seed}")
            res = train(cfg, train_sequences=list(train_seqs))
            trained_on[f"{stage}-seed{seed}"] = sorted(train_seqs)
            timings[f"{stage} seed {seed}"] = time.perf_counter() - t0
            configs[stage.split("-")[0]][stage] = to_dict(cfg)
            if stage.endswith("-heatmap"):
                continue
            assert res.checkpoint is not None
            ev = evaluate_run(scored_data(cfg, win, und), Path(res.checkpoint), test_seqs)
            results[stage.split("-")[0]].append(ev)
    leaked = {k for k, v in trained_on.items() if set(v) & set(test_seqs)}
    if leaked:
        raise RuntimeError(f"runs {sorted(leaked)} trained on a test sequence")

    # 6. latency in this run
    _log("[6/6] latency (batch 1, CPU)")
    steps, warmup = (5, 2) if preset_name == "tiny" else (30, 5)
    lat = latency(preset_name, steps, warmup)
    timings["total"] = time.perf_counter() - t_all

    first = results["frame"][0]
    if any(r.num_frames != first.num_frames for rs in results.values() for r in rs):
        raise RuntimeError("methods were scored on different test frames")
    rows = {
        k: {
            "label": label,
            "seeds": seed_list,
            "metrics": {c: MONO._stats([r.metrics.get(c) for r in results[k]]) for c, _ in COLUMNS},
            "latency": lat[k],
            "paper_MPJPE": paper,
            "config": configs[k],
        }
        for k, (label, paper, _) in METHODS.items()
    }
    meta = {
        "preset": preset_name,
        "seeds": n_seeds,
        "test_actors": list(test),
        "test_sequences": list(test_seqs),
        "train_sequences": list(train_seqs),
        "trained_on": trained_on,
        "test_frames": first.num_frames,
        "window": win,
        "undersample": und,
        "latency_steps": steps,
        "data": {"root": str(data_root), **gen},
        "command": " ".join(["python", *sys.argv]) if sys.argv and sys.argv[0] else "run()",
        "machine": f"{platform.platform()}, {os.cpu_count()} CPUs, torch {torch.__version__}",
        "timings_s": timings,
    }
    doc = {**rows, "meta": meta}
    MONO._atomic_write(
        out / "results.json", (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode()
    )
    md = render_markdown(rows, meta)
    MONO._atomic_write(out / "results.md", md.encode())
    _log(md)
    _log(f"wrote {out / 'results.md'}, {out / 'results.json'} ({timings['total']:.1f} s)")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seeds", type=int, default=None, help="seeds (default 3; tiny: 2)")
    parser.add_argument(
        "--data", type=Path, default=None, help="dataset folder (default data/ablation-<preset>)"
    )
    args = parser.parse_args(argv)
    return run(args.preset, args.out, args.seeds, args.data)


if __name__ == "__main__":
    main()
