"""Learning curve of the monocular first stage: held-out MPJPE against the number of training
actors, beside the no-image mean-pose rows fitted on the same actors.

A first stage that has learned the task gets better with more people to learn from; one that
memorizes its actors does not beat a constant on new ones. The curve shows where this dataset
stops being the limit.

::

    python examples/learning_curve.py --preset cpu --out outputs/learning-curve-cpu

Stages (each timed):

1. data: the demo's synthetic dataset (``--data``, default ``data/ablation-<preset>``, shared
   with the table examples), generated once and reused;
2. split: the demo's test actors (the last ones, fixed by name); the first ``N`` of the training
   actors are the training actors of point ``N`` (nested sets, e.g. 6 of 12 of 24 of 47);
3. per count ``N`` and seed: the demo's first stage (the ``cpu`` preset's EgoWholeBody-style
   model and optimizer), trained on the first ``N`` training actors for the **same number of
   optimizer steps** at every ``N`` (so the points differ in the data only), evaluated on the
   test actors; beside it the mean pose in L and in F fitted on the same ``N`` actors.

Outputs in ``--out``: ``results.md`` (the table), ``results.json`` (per count: first stage per
seed, mean pose rows, ratios, configs, seconds), ``learning_curve.png`` and the run folders
under ``runs/n<N>/seed<k>``. Rerunning the same command resumes: finished runs are reused.
Runs go ``--jobs`` at a time (one process each).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from egogeom.atomic import atomic_path
from egogeom.io import actor_of
from egogeom.metrics import EvaluationResult
from egogeom_models.config import TrainConfig, experiment, to_dict

if (_HERE := str(Path(__file__).resolve().parent)) not in sys.path:
    sys.path.insert(0, _HERE)  # the examples' shared helpers, also when run with runpy
import _common as common  # noqa: E402

COLUMNS = common.COLUMNS


@dataclasses.dataclass(frozen=True)
class CurvePreset:
    """One learning-curve preset.

    Attributes:
        data: the dataset (the demo's, :data:`_common.PRESETS`).
        counts: training-actor counts, ascending.
        steps: optimizer steps of every run (the same at every count; 0: the first stage's
            own epochs, so the steps grow with the data).
        seeds: default seeds per count.
        jobs: runs trained at the same time.
    """

    data: common.DataPreset
    counts: tuple[int, ...]
    steps: int
    seeds: int
    jobs: int


def _curve(name: str, counts: tuple[int, ...], steps: int, seeds: int) -> CurvePreset:
    data = common.PRESETS[name]
    return CurvePreset(data, counts, steps, seeds, data.jobs)


PRESETS: dict[str, CurvePreset] = {
    # CI: 1 and 2 training actors, a few steps.
    "tiny": _curve("tiny", (1, 2), 12, 1),
    # 2 cores: 6 to 47 actors (all the demo's training actors), every run the steps of the demo's
    # final first stage (3 epochs over its 6,796 left and 6,796 mirrored right views in batches
    # of 16).
    "cpu": _curve("cpu", (6, 12, 24, 47), 2547, 1),
    # The paper preset: its first stage's own epochs at every count (steps = 0).
    "paper": _curve("paper", (4, 8, 18), 0, 1),
}


def base_config(preset_name: str, data_root: Path, out: Path, test_actors: Sequence[str]) -> Any:
    """The demo's first-stage run config pointed at the curve's data and ``out``."""
    b = experiment(preset_name).backbone
    data = dataclasses.replace(b.data, root=data_root, test_actors=tuple(test_actors))
    return dataclasses.replace(
        b, data=data, out=out / "runs", progress=preset_name != "tiny", resume=True
    )


def run_config(base: TrainConfig, steps: int, n_windows: int, count: int, seed: int) -> Any:
    """The run of point ``count``: ``steps`` optimizer steps whatever the data size (epochs
    rounded up, ``max_steps`` caps them; ``steps = 0``: the base config's own epochs).

    ``n_windows``: the items of one training epoch. The schedule (cosine) spans the epochs, so
    it ends within one epoch after ``steps``; counting fewer items than an epoch holds would
    stop the run with the learning rate still high."""
    if steps:
        per_epoch = max(n_windows // base.optim.batch_size, 1)
        optim = dataclasses.replace(base.optim, epochs=math.ceil(steps / per_epoch))
        base = dataclasses.replace(base, optim=optim, max_steps=steps)
    return dataclasses.replace(base, seed=seed, out=Path(base.out) / f"n{count}" / f"seed{seed}")


def plot_curve(rows: Mapping[int, Mapping[str, Any]], path: Path) -> None:
    """MPJPE against training actors (log x): first stage (mean ± std) and mean-pose lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = sorted(rows)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    first = [rows[n]["first stage"]["metrics"]["MPJPE"] for n in counts]
    ax.errorbar(
        counts,
        [s["mean"] for s in first],
        yerr=[s["std"] or 0.0 for s in first],
        marker="o",
        capsize=3,
        label="first stage (images)",
    )
    for key, style in ((common.mean_pose_label("L"), "--"), (common.mean_pose_label("F"), ":")):
        ax.plot(
            counts,
            [rows[n][key]["metrics"]["MPJPE"]["mean"] for n in counts],
            style,
            marker=".",
            label=f"{key}: no images",
        )
    ax.set_xscale("log")
    ax.set_xticks(counts, [str(n) for n in counts])
    ax.set_xticks([], minor=True)  # only the counts: no 2 x 10^1 minor labels of the log axis
    ax.set_xlabel("training actors")
    ax.set_ylabel("MPJPE on the test actors (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)


def render_markdown(rows: Mapping[int, Mapping[str, Any]], meta: Mapping[str, Any]) -> str:
    """``results.md``: one line per count with the first stage, the mean poses and the ratio."""
    ml, mf = common.mean_pose_label("L"), common.mean_pose_label("F")
    lines = [
        f"# Learning curve of the first stage (preset `{meta['preset']}`)",
        "",
        f"Test actors {', '.join(meta['test_actors'])} ({meta['test_frames']} frames); "
        + (
            f"{meta['steps']} optimizer steps per run at every count"
            if meta["steps"]
            else "the first stage's own epochs at every count"
        )
        + f"; first stage over {meta['seeds']} seed(s). MPJPE in mm.",
        "",
        f"| training actors | training frames | first stage | {ml} | {mf} | first stage / {ml} |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for n in sorted(rows):
        r = rows[n]
        ratio = r["ratio_to_mean_pose_L"]
        lines.append(
            f"| {n} | {r['train_frames']} | {common.pm(r['first stage']['metrics']['MPJPE'])} | "
            f"{common.pm(r[ml]['metrics']['MPJPE'])} | {common.pm(r[mf]['metrics']['MPJPE'])} | "
            f"{'—' if ratio is None else f'{ratio:.2f}'} |"
        )
    return "\n".join([*lines, "", *common.footer(meta)])


def run(
    preset_name: str,
    out: Path,
    seeds: int | None = None,
    data: Path | None = None,
    jobs: int | None = None,
) -> dict[str, Any]:
    """Runs the whole curve; returns the ``results.json`` content."""
    p = PRESETS[preset_name]
    setup = common.prepare(
        preset_name,
        out,
        p.seeds if seeds is None else seeds,
        data,
        stages=3,
        presets=PRESETS,
        data_preset=p.data,
    )
    out, seed_list, timings = setup.out, setup.seed_list, setup.timings
    test_seqs = setup.test_sequences
    train_actors = sorted({actor_of(s) for s in setup.train_sequences})
    if len(train_actors) < max(p.counts):
        raise RuntimeError(
            f"learning curve: {len(train_actors)} training actors, the preset needs {max(p.counts)}"
        )
    base = base_config(preset_name, setup.data_root, out, setup.test_actors)
    steps = p.steps

    # 3. runs: counts x seeds, `jobs` at a time
    t0 = time.perf_counter()
    common.log(f"[3/3] first stage on {list(p.counts)} training actors x seeds {seed_list}")
    jobs_list, keys, seen_of = [], [], {}
    for n in p.counts:
        actors = set(train_actors[:n])
        seen = [s for s in setup.train_sequences if actor_of(s) in actors]
        seen_of[n] = seen
        n_windows = common.count_windows(base, seen, train=True)
        for seed in seed_list:
            cfg = run_config(base, steps, n_windows, n, seed)
            jobs_list.append((cfg, seen, list(test_seqs)))
            keys.append((n, seed))
    n_jobs = p.jobs if jobs is None else int(jobs)
    done = common.run_parallel(common.train_and_evaluate, jobs_list, n_jobs)
    results: dict[int, list[EvaluationResult]] = {n: [] for n in p.counts}
    seconds: dict[int, list[float]] = {n: [] for n in p.counts}
    for (n, seed), (res, sec) in zip(keys, done, strict=True):
        results[n].append(res)
        seconds[n].append(sec)
        common.log(f"      {n:>3} actors, seed {seed}: MPJPE {res['MPJPE']:.2f} mm ({sec:.0f} s)")
    timings["first stage runs (train + test evaluation)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rows: dict[int, dict[str, Any]] = {}
    ml = common.mean_pose_label("L")
    for n in p.counts:
        mean_rows, _ = common.mean_pose_rows(base, seen_of[n], test_seqs)
        first = {
            "seeds": seed_list,
            "metrics": common.metric_stats(results[n]),
            "per_part": common.part_stats(results[n]),
            "seconds": seconds[n],
        }
        rows[n] = {
            "train_actors": n,
            "train_sequences": seen_of[n],
            "train_frames": mean_rows[ml]["fit_frames"],
            "first stage": first,
            **mean_rows,
            "ratio_to_mean_pose_L": common.mpjpe_ratio(first, mean_rows[ml]),
        }
    timings["mean-pose rows (fit + test evaluation)"] = time.perf_counter() - t0
    plot_curve(rows, out / "learning_curve.png")

    config = {**to_dict(base), "seed": None, "out": str(base.out)}
    meta = setup.meta(
        test_frames=results[p.counts[0]][0].num_frames,
        counts=list(p.counts),
        steps=steps,
        jobs=n_jobs,
        first_stage_config=config,
    )
    doc = {**{str(n): r for n, r in rows.items()}, "meta": meta}
    md = render_markdown(rows, meta)
    common.write_results(out, doc, md)
    common.log("results (test actors):\n")
    common.log(md)
    common.log(f"wrote {out / 'results.md'}, {out / 'results.json'}, {out / 'learning_curve.png'}")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return common.main(
        __doc__,
        run,
        argv,
        presets=PRESETS,
        seeds_help="first-stage seeds per count (default 1)",
        options={"--jobs": (int, "runs trained at the same time (default: the preset's)")},
    )


if __name__ == "__main__":
    main()
