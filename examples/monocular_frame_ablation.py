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
2. split: the last actors (the preset's ``n_test_actors``: 7 on ``cpu``) are the test actors,
   fixed by name; nothing is tuned on them;
3. cross-training caching of the first stage (k folds by actor + a final model on all training
   actors that predicts the test actors): every cached prediction comes from a model that never
   saw that frame's sequence;
4. refiners L, M, F, L+, F+: the same cached predictions, epochs and seeds for every row,
   repeated over ``--seeds`` seeds; plus the ``initial`` row (the first stage alone) and the
   no-image rows ``mean pose (L)`` / ``mean pose (F)`` (the training actors' mean joints in L or
   in the tracked F, :class:`egogeom_models.models.MeanPose`), with the first stage's MPJPE
   ratio to ``mean pose (L)``;
5. evaluation on the test actors with :class:`egogeom.metrics.Evaluator`.

Outputs in ``--out``: ``results.md`` (the table beside the paper's numbers), ``results.json``
(per row: per-seed values, mean, std, config, timings), ``per_joint_errors.png``, and the run
folders under ``runs/`` (configs, checkpoints with their training sequences, logs) and the cache
under ``cache/``. Rerunning the same command resumes: finished runs and caches are reused.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from torch import Tensor, nn

from egogeom.atomic import atomic_path
from egogeom.metrics import EvaluationResult
from egogeom_models.base import last_frame
from egogeom_models.caching import cross_train_cache
from egogeom_models.config import Experiment, experiment, to_dict
from egogeom_models.data import ResumableSampler, build_dataset, jointset_name, make_loader
from egogeom_models.models.refiner import RefinerConfig
from egogeom_models.training import evaluate

if (_HERE := str(Path(__file__).resolve().parent)) not in sys.path:
    sys.path.insert(0, _HERE)  # the examples' shared helpers, also when run with runpy
import _common as common  # noqa: E402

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
COLUMNS = common.COLUMNS
PRESETS = common.PRESETS


class CachedInitial(nn.Module):
    """The first stage alone: returns the cached prediction ``initial_cam`` unchanged, so the
    ``initial`` row goes through exactly the same evaluation protocol as the refiners."""

    inputs: ClassVar[frozenset[str]] = frozenset({"initial_cam"})

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        return {"joints_cam": last_frame(batch["initial_cam"], "initial_cam")}

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"]


# ------------------------------------------------------------------------------------- stages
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


def row_config(r_cfg: Any, row: str, seed: int) -> Any:
    """The run config of one refiner (row, seed): the row's frame and conditioning, its own
    resumable run folder."""
    frame, condition = ROWS[row]
    model = dataclasses.replace(r_cfg.model, frame=frame, condition=condition)
    assert isinstance(model, RefinerConfig)
    return dataclasses.replace(
        r_cfg, model=model, seed=seed, out=Path(r_cfg.out) / row / f"seed{seed}", resume=True
    )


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
    rows: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    mean_rows: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``results.md``: the paper-style table (learners, then the no-image ``mean_rows``), the
    first stage's ratio to ``mean pose (L)``, the upper/lower split and the run's facts."""
    mean_rows = mean_rows or {}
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
        cells = [common.pm(r["metrics"][k]) for k, _ in COLUMNS]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
    lines += [common.mean_pose_line(r, trailing=1) for r in mean_rows.values()]
    lines += [common.gt_row(meta["gt_reference"], trailing=1), ""]
    ratio = mean_rows.get(common.mean_pose_label("L"), {}).get("first_stage_MPJPE_ratio")
    if ratio is not None:
        lines += [f"first stage / mean pose (L): {ratio:.2f} (MPJPE)", ""]
    if mean_rows:
        lines += [common.mean_pose_note(mean_rows), ""]
    parts = {**rows, **mean_rows}
    lines += common.part_table("Refinement Frame", parts, ("initial", *ROWS, *mean_rows))
    return "\n".join([*lines, "", *common.footer(meta)])


# ------------------------------------------------------------------------------------- driver
def run(
    preset_name: str, out: Path, seeds: int | None = None, data: Path | None = None
) -> dict[str, Any]:
    """Runs the whole ablation; returns the ``results.json`` content."""
    setup = common.prepare(preset_name, out, seeds, data, stages=5)
    p, out, seed_list, timings = setup.preset, setup.out, setup.seed_list, setup.timings
    test_seqs = setup.test_sequences
    exp = configure(preset_name, setup.data_root, out, setup.test_actors)

    # 3. cross-training caching of the first stage
    t0 = time.perf_counter()
    common.log(
        f"[3/5] cross-training caching: k = {p.folds} folds + final model, {p.jobs} at a time"
    )
    report = cross_train_cache(exp.backbone, k=p.folds, jobs=p.jobs)
    timings["cross-training caching"] = time.perf_counter() - t0
    for run_name, seen in report.trained_on.items():
        common.log(f"      {run_name}: trained on {len(seen)} sequences")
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
    t0 = time.perf_counter()
    mean_rows, mean_results = common.mean_pose_rows(exp.refiner, setup.train_sequences, test_seqs)
    timings["mean-pose rows (fit + test evaluation)"] = time.perf_counter() - t0
    n_test = results["initial"][0].num_frames
    if any(r.num_frames != n_test for r in mean_results.values()):
        raise RuntimeError("the mean-pose rows were scored on other test frames")
    common.log(f"[4/5] refiners {list(ROWS)} x seeds {seed_list}")
    row_seconds: dict[str, list[float]] = {}
    t0 = time.perf_counter()
    keys = [(row, seed) for row in ROWS for seed in seed_list]
    jobs = [(row_config(exp.refiner, r, k), setup.train_sequences, test_seqs) for r, k in keys]
    done = common.run_parallel(common.train_and_evaluate, jobs, p.jobs)
    for row in ROWS:
        results[row], row_seconds[row] = [], []
    for (row, seed), (res, sec) in zip(keys, done, strict=True):
        results[row].append(res)
        row_seconds[row].append(sec)
        common.log(f"      {row:<2} seed {seed}: MPJPE {res['MPJPE']:.2f} mm ({sec:.1f} s)")
    timings["refiners (train + test evaluation)"] = time.perf_counter() - t0

    # 5. tables and files
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    for name, rs in results.items():
        rows[name] = {
            "seeds": [0] if name == "initial" else seed_list,
            "metrics": common.metric_stats(rs),
            "per_part": common.part_stats(rs),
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
    mean_L = mean_rows[common.mean_pose_label("L")]
    mean_L["first_stage_MPJPE_ratio"] = common.mpjpe_ratio(rows["initial"], mean_L)
    plot_errors(
        {"initial": results["initial"][0], "L": results["L"][0], "F": results["F"][0]},
        out / "per_joint_errors.png",
    )
    timings["tables and plot"] = time.perf_counter() - t0

    meta = setup.meta(
        test_frames=results["initial"][0].num_frames,
        folds=p.folds,
        cache_runs={k: sorted(v) for k, v in report.trained_on.items()},
        gt_reference=results["initial"][0].gt_reference,
    )
    doc = {**rows, **mean_rows, "meta": meta}
    md = render_markdown(rows, meta, mean_rows)
    common.write_results(out, doc, md)
    common.log("[5/5] results (test actors):\n")
    common.log(md)
    common.log(
        f"wrote {out / 'results.md'}, {out / 'results.json'}, {out / 'per_joint_errors.png'}"
    )
    common.log(f"total wall time {timings['total']:.1f} s ({timings['total'] / 60:.1f} min)")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return common.main(__doc__, run, argv, seeds_help="refiner seeds (default 3; tiny: 2)")


if __name__ == "__main__":
    main()
