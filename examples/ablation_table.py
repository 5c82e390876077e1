"""The stereo ablation of the FRAME paper (Tab. "ablations"), end to end.

Every row of :data:`egogeom_models.models.frame_model.fusion.ABLATION_ROWS` ("w/o stereo" ...
"Ours (STF)")
on the same data and protocol as ``examples/monocular_frame_ablation.py``:

::

    python examples/ablation_table.py --preset cpu --out outputs/ablation-stereo-cpu

Stages (each timed):

1. data: the monocular example's synthetic dataset (same generator preset and overrides, same
   default folder ``data/ablation-<preset>``: generated once, reused by both examples);
2. split: the last actors (the preset's ``n_test_actors``: 7 on ``cpu``) are the test actors,
   fixed by name; nothing is tuned on them;
3. first stages, one per backbone the rows need, each trained once (seed 0) on every training
   actor: the monocular EgoWholeBody-style model ("w/o stereo"), the stereo backbone with
   independent heads and a fixed soft-argmax temperature, with the shared head (SH), and with SH
   and the learnable temperature (LSA). The rows with cross-training (CT) read the k-fold cache
   of their backbone (every training prediction from a model that never saw its sequence); the
   rows without CT read the final backbone's predictions of its own training sequences (an
   ``in_sample`` cache, declared in its sidecar so that the leak guard lets it through). The
   test actors always get the final backbone's predictions. With ``--paired-backbones`` every
   first stage is trained once per seed (``<key>-seed<k>``) and second-stage seed k reads
   first-stage seed k, so that a row's spread includes its first stage's training noise (the
   SH/LSA rows differ in their first stage: without pairing their gaps mix design and one
   backbone draw);
4. second stages on the cached predictions, over ``--seeds`` seeds: the fusion variants (the
   parameter-free ``avg`` rows are evaluated once) and the STF. All rows use the STF's windows
   (T steps at 15 Hz), so every row trains and is scored on exactly the same frames (the last
   frame of each window); plus the no-image rows ``mean pose (L)`` / ``mean pose (F)`` (the
   training actors' mean joints in L or in the tracked F, :class:`egogeom_models.models.MeanPose`,
   scored on the same windows);
5. evaluation on the test actors with :class:`egogeom.metrics.Evaluator`.

Outputs in ``--out``: ``results.md`` (the table beside the paper's MPJPE), ``results.json``
(keyed by row name: per-seed values, mean, std, config, timings), the run folders under
``runs/`` and the caches under ``cache/``. Rerunning the same command resumes.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from egogeom.io import list_actions
from egogeom.metrics import EvaluationResult
from egogeom_models.caching import cache_dir, cache_predictions, config_hash, cross_train_cache
from egogeom_models.config import (
    TrainConfig,
    experiment,
    learned_from,
    stereo_experiment,
    to_dict,
)
from egogeom_models.models import Fusion
from egogeom_models.models.frame_model.fusion import ABLATION_ROWS, AblationRow
from egogeom_models.training import train
from egogeom_models.training.evaluate import load_model
from egogeom_models.training.loop import num_threads

if (_HERE := str(Path(__file__).resolve().parent)) not in sys.path:
    sys.path.insert(0, _HERE)  # the examples' shared helpers, also when run with runpy
import _common as common  # noqa: E402

PRESETS = common.PRESETS
COLUMNS = common.COLUMNS


def row_name(row: AblationRow) -> str:
    """Unique key of a row (the paper repeats a label in two frames): ``"<label> [<frame>]"``."""
    return f"{row.label} [{row.frame}]"


def backbone_key(row: AblationRow) -> str:
    """Run/cache name of the first stage a row reads."""
    if row.backbone is None:
        return "egowholebody"
    sh, lsa = row.backbone.get("shared_head", True), row.backbone.get("lsa", True)
    return "stereo" + ("_sh" if sh else "_indep") + ("_lsa" if lsa else "")


# ------------------------------------------------------------------------------------ stages
def backbone_configs(
    name: str, data_root: Path, out: Path, test: tuple[str, ...], seed: int = 0
) -> dict[str, TrainConfig]:
    """The first-stage :class:`TrainConfig` of every backbone key the rows use, trained with
    ``seed`` (run folder and cache ``<key>``; ``<key>-seed<k>`` for ``seed = k > 0``)."""
    mono, stereo = experiment(name).backbone, stereo_experiment(name).backbone
    progress = name != "tiny"
    cfgs: dict[str, TrainConfig] = {}
    for row in ABLATION_ROWS:
        key = backbone_key(row)
        name_s = key if seed == 0 else f"{key}-seed{seed}"
        base = mono if row.backbone is None else stereo
        model = base.model
        if row.backbone is not None:
            model = dataclasses.replace(model, **row.backbone)
        data = dataclasses.replace(
            base.data, root=data_root, test_actors=test, cache_root=out / "cache", cache_name=name_s
        )
        cfgs[key] = dataclasses.replace(
            base,
            model=model,
            data=data,
            seed=seed,
            out=out / "runs" / "backbones" / name_s,
            progress=progress,
        )
    return cfgs


def _hash(cfg: TrainConfig, **extra: Any) -> str:
    hashed = learned_from(to_dict(cfg), ("model", "data", "optim", "seed"))
    return config_hash({**hashed, **extra})


def _cached(cfg: TrainConfig, seqs: Sequence[str], name: str, h: str) -> bool:
    root = Path(cfg.data.cache_root)
    for s in seqs:
        for a in list_actions(cfg.data.root, s):
            try:
                meta = json.loads((cache_dir(root, s, a, name) / "meta.json").read_text())
            except (OSError, ValueError):
                return False
            if meta.get("config_hash") != h:
                return False
    return True


def in_sample_cache(
    cfg: TrainConfig, train_seqs: Sequence[str], test_seqs: Sequence[str]
) -> tuple[str, float]:
    """The no-CT cache ``<key>-insample``: the final backbone (trained on every training actor)
    predicts its own training sequences (declared ``in_sample``) and the test actors. Trains the
    final model when the CT stage did not (same config, same run folder). Returns the cache name
    and the seconds spent."""
    t0 = time.perf_counter()
    name = f"{cfg.data.cache_name}-insample"
    final_cfg = dataclasses.replace(
        cfg,
        out=Path(cfg.out) / "final",
        resume=True,
        data=dataclasses.replace(cfg.data, val_actors=()),
    )
    res = train(final_cfg, train_sequences=list(train_seqs))
    h = _hash(cfg, in_sample=True, global_step=res.global_step)
    if not _cached(cfg, [*train_seqs, *test_seqs], name, h):
        model, _ = load_model(res.checkpoint) if res.checkpoint else (res.module, None)
        base = {
            "name": name,
            "run": "final",
            "fold": "final",
            "trained_on": sorted(train_seqs),
            "config_hash": h,
            "checkpoint": str(res.checkpoint),
            "global_step": res.global_step,
        }
        with num_threads(cfg.num_threads):
            for seqs, in_sample in ((train_seqs, True), (test_seqs, False)):
                cache_predictions(
                    model,
                    cfg.data,
                    list(seqs),
                    name,
                    {**base, "in_sample": in_sample},
                    cache_root=cfg.data.cache_root,
                    batch_size=cfg.optim.eval_batch_size,
                    progress=cfg.progress,
                )
    return name, time.perf_counter() - t0


def second_stage_config(
    name: str,
    row: AblationRow,
    data_root: Path,
    out: Path,
    test: tuple[str, ...],
    cache: str,
    folder: str = "rows",
) -> TrainConfig:
    """The fusion or STF run of a row, on the STF's windows and the row's cache, in
    ``out/runs/<folder>/<row slug>``."""
    exp = stereo_experiment(name)
    base = exp.stf if row.fusion is None else exp.fusion
    model = base.model if row.fusion is None else dataclasses.replace(base.model, **row.fusion)
    data = dataclasses.replace(
        base.data,
        root=data_root,
        test_actors=test,
        cache_root=out / "cache",
        cache_name=cache,
        window=exp.stf.data.window,
        undersample=exp.stf.data.undersample,
    )
    slug = row_name(row).replace("/", "").replace("+", "_").replace(" ", "_").replace("[", "")
    slug = slug.replace("]", "").replace("(", "").replace(")", "").lower()
    return dataclasses.replace(
        base, model=model, data=data, out=out / "runs" / folder / slug, progress=name != "tiny"
    )


def evaluate_fixed(cfg: TrainConfig, test_seqs: Sequence[str]) -> EvaluationResult:
    """A parameter-free fusion (``avg``) under the same evaluation protocol."""
    return common.evaluate_on(Fusion(cfg.model).eval(), cfg, test_seqs)


def render_markdown(
    rows: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    mean_rows: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``results.md``: the paper-style table with the paper's MPJPE beside ours, then the
    no-image ``mean_rows``."""
    mean_rows = mean_rows or {}
    head = (
        "| Method | Frame | CT | "
        + " | ".join(f"{k} ({u})" for k, u in COLUMNS)
        + " | Paper MPJPE (mm) |"
    )
    first_stages = (
        "first stages trained once per seed, second-stage seed k on first-stage seed k (the "
        "spread includes the first stage's training noise; rows without parameters: one "
        "evaluation per first stage)"
        if meta.get("paired_backbones")
        else "first stages trained once (seed 0; rows without parameters: one evaluation)"
    )
    lines = [
        f"# Stereo ablation (preset `{meta['preset']}`)",
        "",
        f"Mean ± sample std over {meta['seeds']} second-stage seeds "
        f"({', '.join(map(str, meta['seed_list']))}); "
        f"test actors {', '.join(meta['test_actors'])} ({meta['test_frames']} frames, the last "
        f"frames of the STF's windows: T = {meta['window']} steps, undersample "
        f"{meta['undersample']}); {first_stages}; k = {meta['folds']} cross-training folds.",
        "",
        head,
        "|---|---|---|" + "---:|" * (len(COLUMNS) + 1),
    ]
    for r in rows.values():
        cells = [common.pm(r["metrics"][k]) for k, _ in COLUMNS]
        lines.append(
            f"| {r['label']} | {r['frame']} | {'yes' if r['cross_training'] else 'no'} | "
            + " | ".join(cells)
            + f" | {r['paper_MPJPE']:.2f} |"
        )
    lines += [
        common.mean_pose_line(r, lead=(r["frame"], "—"), trailing=1) for r in mean_rows.values()
    ]
    if mean_rows:
        lines += ["", common.mean_pose_note(mean_rows)]
    lines += ["", "Backbone per row (first stage, cache):", "", "| Method | backbone | cache |"]
    lines.append("|---|---|---|")
    for key, r in rows.items():
        lines.append(f"| {key} | {r['backbone']} | `{r['cache']}` |")
    return "\n".join([*lines, "", *common.footer(meta)])


# ------------------------------------------------------------------------------------- driver
def run(
    preset_name: str,
    out: Path,
    seeds: int | None = None,
    data: Path | None = None,
    paired_backbones: bool = False,
) -> dict[str, Any]:
    """Runs the whole ablation; returns the ``results.json`` content.

    With ``paired_backbones`` every first stage is trained once per seed and second-stage seed
    k reads the caches of first-stage seed k, so that each row's spread includes the
    first stage's training noise (second-stage runs in ``runs/rows-paired``)."""
    setup = common.prepare(
        preset_name,
        out,
        seeds,
        data,
        stages=5,
        data_preset=common.TEMPORAL_PRESETS[preset_name],
        data_name="temporal",
    )
    p, out, seed_list, timings = setup.preset, setup.out, setup.seed_list, setup.timings
    data_root, test_actors = setup.data_root, setup.test_actors
    train_seqs, test_seqs = setup.train_sequences, setup.test_sequences
    bb_seeds = seed_list if paired_backbones else [0]

    # 3. first stages and their caches, per first-stage seed
    bb_cfgs = {s: backbone_configs(preset_name, data_root, out, test_actors, s) for s in bb_seeds}
    caches: dict[tuple[str, bool, int], str] = {}
    cache_runs: dict[str, dict[str, list[str]]] = {}
    for bseed, cfgs in bb_cfgs.items():
        for key, cfg in cfgs.items():
            t0 = time.perf_counter()
            name = cfg.data.cache_name
            needs = {r.cross_training for r in ABLATION_ROWS if backbone_key(r) == key}
            if True in needs:
                common.log(f"[3/5] {name}: cross-training caching, k = {p.folds} folds + final")
                report = cross_train_cache(cfg, k=p.folds)
                if set(report.test) != set(test_seqs) or any(
                    set(seen) & set(test_seqs) for seen in report.trained_on.values()
                ):
                    raise RuntimeError(f"caching {name}: a first-stage run saw a test sequence")
                caches[(key, True, bseed)] = name
                cache_runs[name] = {k: sorted(v) for k, v in report.trained_on.items()}
            if False in needs:
                common.log(f"[3/5] {name}: final model + in-sample cache (rows without CT)")
                caches[(key, False, bseed)], _ = in_sample_cache(cfg, train_seqs, test_seqs)
                cache_runs.setdefault(name, {})["final"] = sorted(train_seqs)
            timings[f"first stage {name}"] = time.perf_counter() - t0

    # 4. second stages
    folder = "rows-paired" if paired_backbones else "rows"
    common.log(f"[4/5] rows x seeds {seed_list} (first-stage seeds {bb_seeds})")
    results: dict[str, list[EvaluationResult]] = {}
    rows: dict[str, dict[str, Any]] = {}
    t_rows = time.perf_counter()
    for row in ABLATION_ROWS:
        key = row_name(row)
        row_caches = {b: caches[(backbone_key(row), row.cross_training, b)] for b in bb_seeds}
        cfg_of = {
            b: second_stage_config(preset_name, row, data_root, out, test_actors, c, folder)
            for b, c in row_caches.items()
        }
        cfg = cfg_of[0]
        t0 = time.perf_counter()
        fixed = row.fusion is not None and row.fusion.get("merge") == "avg"
        if fixed:  # no parameters: one evaluation per first-stage seed
            results[key] = [evaluate_fixed(c, test_seqs) for c in cfg_of.values()]
            seconds, used = [], bb_seeds
        else:
            results[key], seconds, used = [], [], seed_list
            for seed in seed_list:
                c = cfg_of[seed if paired_backbones else 0]
                run_cfg = dataclasses.replace(
                    c, seed=seed, out=Path(c.out) / f"seed{seed}", resume=True
                )
                res = train(run_cfg, eval_sequences=list(test_seqs))
                assert res.eval is not None
                results[key].append(res.eval)
                seconds.append(res.seconds)
        mp = [r["MPJPE"] for r in results[key]]
        common.log(
            f"      {key:<28} MPJPE {', '.join(f'{v:.2f}' for v in mp)} mm "
            f"({time.perf_counter() - t0:.1f} s)"
        )
        rows[key] = {
            "label": row.label,
            "frame": row.frame,
            "cross_training": row.cross_training,
            "backbone": backbone_key(row),
            "cache": row_caches[0],
            "caches": list(row_caches.values()),
            "seeds": used,
            "metrics": common.metric_stats(results[key]),
            "paper_MPJPE": row.paper_mpjpe_mm,
            "seconds": seconds,
            "config": to_dict(cfg),
            "backbone_config": to_dict(bb_cfgs[0][backbone_key(row)]),
        }
    timings["second stages (train + test evaluation)"] = time.perf_counter() - t_rows

    # the no-image rows, on the STF's windows like every row
    t0 = time.perf_counter()
    stf_row = next(r for r in ABLATION_ROWS if r.fusion is None)
    stf_cfg = second_stage_config(
        preset_name,
        stf_row,
        data_root,
        out,
        test_actors,
        caches[(backbone_key(stf_row), stf_row.cross_training, 0)],
        folder,
    )
    mean_rows, mean_results = common.mean_pose_rows(stf_cfg, train_seqs, test_seqs)
    timings["mean-pose rows (fit + test evaluation)"] = time.perf_counter() - t0

    first = next(iter(results.values()))[0]
    scored = [r for rs in results.values() for r in rs] + list(mean_results.values())
    if any(r.num_frames != first.num_frames for r in scored):
        raise RuntimeError("rows were scored on different test frames")
    stf_data = stereo_experiment(preset_name).stf.data
    meta = setup.meta(
        test_frames=first.num_frames,
        window=stf_data.window,
        undersample=stf_data.undersample,
        folds=p.folds,
        backbone_seeds=bb_seeds,
        paired_backbones=paired_backbones,
        cache_runs=cache_runs,
    )
    doc = {**rows, **mean_rows, "meta": meta}
    md = render_markdown(rows, meta, mean_rows)
    common.write_results(out, doc, md)
    common.log("[5/5] results (test actors):\n")
    common.log(md)
    common.log(f"wrote {out / 'results.md'}, {out / 'results.json'}")
    common.log(f"total wall time {timings['total']:.1f} s ({timings['total'] / 60:.1f} min)")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return common.main(
        __doc__,
        run,
        argv,
        seeds_help="second-stage seeds (default 3; tiny: 2)",
        flags={
            "--paired-backbones": "train every first stage once per seed; second-stage seed k "
            "reads first-stage seed k (the spread then includes the first stage's noise)"
        },
    )


if __name__ == "__main__":
    main()
