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
   (every method scored on exactly the same frames: each window's last frame), beside the
   no-image rows ``mean pose (L)`` / ``mean pose (F)`` (the training actors' mean joints in L or
   in the tracked F, :class:`egogeom_models.models.MeanPose`, on the same windows);
6. latency: one streaming step at batch 1 per method with ``benchmarks/bench_inference.py``'s
   builders and timer, in this run, ratios to FRAME.

Outputs in ``--out``: ``results.md`` and ``results.json`` (written atomically), run folders under
``runs/``. Rerunning the same command resumes.
"""

from __future__ import annotations

import dataclasses
import runpy
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from egogeom.metrics import EvaluationResult
from egogeom_models.caching import cross_train_cache
from egogeom_models.config import TrainConfig, baseline_experiment, stereo_experiment, to_dict
from egogeom_models.models.frame_model.fusion import ABLATION_ROWS
from egogeom_models.training import train
from egogeom_models.training.evaluate import load_model

if (_HERE := str(Path(__file__).resolve().parent)) not in sys.path:
    sys.path.insert(0, _HERE)  # the examples' shared helpers, also when run with runpy
import _common as common  # noqa: E402
import ablation_table as ABL  # noqa: E402

PRESETS = common.PRESETS
COLUMNS = common.COLUMNS
BENCH = runpy.run_path(str(Path(_HERE).parent / "benchmarks" / "bench_inference.py"))


#: The rows: key -> (label, the paper's MPJPE in mm, benchmark row).
METHODS: dict[str, tuple[str, float, str]] = {
    "egoglass": ("EgoGlass", 105.56, "egoglass"),
    "unrealego": ("UnrealEgo", 104.81, "unrealego"),
    "egoposeformer": ("EgoPoseFormer-style (L)", 69.18, "egoposeformer"),
    "frame": ("FRAME (STF)", 47.53, "frame"),
}
#: The paper's inference times (ms, RTX 3090, Tab. "methods").
PAPER_MS = {"egoglass": 8.97, "unrealego": 6.87, "egoposeformer": 14.36, "frame": 2.68}
STF_ROW = next(r for r in ABLATION_ROWS if r.label == "Ours (STF)")


def scored_data(cfg: TrainConfig, window: int, undersample: int) -> TrainConfig:
    """``cfg`` read on the STF's windows (the model sees the last frame of each)."""
    return dataclasses.replace(
        cfg, data=dataclasses.replace(cfg.data, window=window, undersample=undersample)
    )


def evaluate_run(cfg: TrainConfig, checkpoint: Path, test_seqs: Sequence[str]) -> EvaluationResult:
    """A trained run's checkpoint on the test sequences read with ``cfg.data``."""
    return common.evaluate_on(load_model(checkpoint)[0], cfg, test_seqs)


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


def render_markdown(
    rows: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    mean_rows: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``results.md``: the methods with latency, then the no-image ``mean_rows``."""
    mean_rows = mean_rows or {}
    head = ["method", *(f"{k} ({u})" for k, u in COLUMNS), "ms", "x FRAME"]
    head += ["paper MPJPE", "paper ms", "paper x FRAME"]
    lines = [
        f"# Methods ({meta['preset']} preset, {meta['seeds']} seed(s), test actors "
        f"{', '.join(meta['test_actors'])}, {meta['test_frames']} test frames)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    ref = rows["frame"]["latency"].get("median_ms")
    for key, r in rows.items():
        lat = r["latency"].get("median_ms")
        cells = [r["label"], *(common.pm(r["metrics"][k]) for k, _ in COLUMNS)]
        cells += [f"{lat:.2f}" if lat else "—", f"{lat / ref:.2f}" if lat and ref else "—"]
        paper_ms = PAPER_MS[key]
        cells += [
            f"{r['paper_MPJPE']:.2f}",
            f"{paper_ms:.2f}",
            f"{paper_ms / PAPER_MS['frame']:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [common.mean_pose_line(r, trailing=5) for r in mean_rows.values()]
    lines.append(common.gt_row(meta["gt_reference"], trailing=5))
    if mean_rows:
        lines += ["", common.mean_pose_note(mean_rows)]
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
    setup = common.prepare(
        preset_name,
        out,
        seeds,
        data,
        stages=6,
        data_preset=common.TEMPORAL_PRESETS[preset_name],
        data_name="temporal",
    )
    p, out, seed_list, timings = setup.preset, setup.out, setup.seed_list, setup.timings
    data_root, test = setup.data_root, setup.test_actors
    train_seqs, test_seqs = setup.train_sequences, setup.test_sequences
    stf_data = stereo_experiment(preset_name).stf.data
    win, und = stf_data.window, stf_data.undersample

    # 3. FRAME: the ablation's STF row, its functions and run folders
    t0 = time.perf_counter()
    key = ABL.backbone_key(STF_ROW)
    bb = ABL.backbone_configs(preset_name, data_root, out, test)[key]
    common.log(f"[3/6] FRAME: {key} cross-training caching (k = {p.folds}), then the STF per seed")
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
            common.log(f"[4/6] {stage} seed {seed}")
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
    common.log("[6/6] latency (batch 1, CPU)")
    steps, warmup = (5, 2) if preset_name == "tiny" else (30, 5)
    lat = latency(preset_name, steps, warmup)

    # the no-image rows, on the STF's windows like every method
    t0 = time.perf_counter()
    mean_rows, mean_results = common.mean_pose_rows(stf_cfg, train_seqs, test_seqs)
    timings["mean-pose rows (fit + test evaluation)"] = time.perf_counter() - t0

    first = results["frame"][0]
    scored = [r for rs in results.values() for r in rs] + list(mean_results.values())
    if any(r.num_frames != first.num_frames for r in scored):
        raise RuntimeError("methods were scored on different test frames")
    rows = {
        k: {
            "label": label,
            "seeds": seed_list,
            "metrics": common.metric_stats(results[k]),
            "latency": lat[k],
            "paper_MPJPE": paper,
            "config": configs[k],
        }
        for k, (label, paper, _) in METHODS.items()
    }
    meta = setup.meta(
        trained_on=trained_on,
        test_frames=first.num_frames,
        window=win,
        undersample=und,
        latency_steps=steps,
        gt_reference=first.gt_reference,
    )
    doc = {**rows, **mean_rows, "meta": meta}
    md = render_markdown(rows, meta, mean_rows)
    common.write_results(out, doc, md)
    common.log(md)
    common.log(f"wrote {out / 'results.md'}, {out / 'results.json'} ({timings['total']:.1f} s)")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return common.main(__doc__, run, argv)


if __name__ == "__main__":
    main()
