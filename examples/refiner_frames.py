"""The floor-frame effect in a second architecture: the EgoPoseFormer-style model with its
anchors and offsets in L, M or F (issue 7).

The same stereo model (:class:`egogeom_models.models.EgoPoseFormer`: ResNet-18 + light FPN, pose
proposal, deformable stereo refiner) is trained three times from images, changing only
``frame``: ``"L"`` (the left camera, the original), ``"M"`` (the rig's middle) or ``"F"`` (the
floor frame of the *tracked* device pose). Same data, split, epochs and seeds for every frame.

::

    python examples/refiner_frames.py --preset cpu --out outputs/refiner-frames-cpu

Stages (each timed):

1. data: the monocular example's synthetic dataset (same generator preset and overrides, same
   default folder ``data/ablation-<preset>``: generated once, reused by every example);
2. split: the last actors (the preset's ``n_test_actors``: 7 on ``cpu``) are the test actors,
   fixed by name; nothing is tuned on them;
3. for each frame and seed: one model trained on the training actors (both views), evaluated on
   the test actors with :class:`egogeom.metrics.Evaluator` (world frame, all seven metrics),
   beside the no-image rows ``mean pose (L)`` / ``mean pose (F)`` (the training actors' mean
   joints in L or in the tracked F, :class:`egogeom_models.models.MeanPose`).

Outputs in ``--out``: ``results.md`` (mean ± sample std over seeds), ``results.json`` (keyed
``"L"``, ``"M"``, ``"F"``: per-seed values, mean, std, config, seconds; ``"mean pose (L)"``,
``"mean pose (F)"``: one deterministic evaluation; plus ``meta``) and the run
folders under ``runs/<frame>/seed<k>`` (config, checkpoints with their training sequences,
logs). Rerunning the same command resumes: finished runs are reused.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from egogeom.metrics import EvaluationResult
from egogeom_models.config import (
    REFINER_FRAMES_PRESETS,
    TrainConfig,
    refiner_frames_preset,
    to_dict,
)
from egogeom_models.training import train

if (_HERE := str(Path(__file__).resolve().parent)) not in sys.path:
    sys.path.insert(0, _HERE)  # the examples' shared helpers, also when run with runpy
import _common as common  # noqa: E402

FRAMES = ("L", "M", "F")
COLUMNS = common.COLUMNS
#: The paper has no refiner-frame table; its EgoPoseFormer row (camera frame) is 69.18 mm.
PAPER_MPJPE = {"L": 69.18}


#: The preset names; each run is :func:`egogeom_models.config.refiner_frames_preset`.
PRESETS = REFINER_FRAMES_PRESETS


def base_config(
    preset_name: str, data_root: Path, out: Path, test_actors: tuple[str, ...]
) -> TrainConfig:
    """The run config shared by every frame (frame ``"L"``; :func:`train_frame` swaps it): the
    preset's run on this example's dataset, test actors and ``out``."""
    cfg = refiner_frames_preset(preset_name)
    data = dataclasses.replace(cfg.data, root=data_root, test_actors=test_actors)
    return dataclasses.replace(cfg, data=data, out=out / "runs")


def train_frame(
    base: TrainConfig, frame: str, seed: int, test_sequences: Sequence[str]
) -> tuple[EvaluationResult, float, TrainConfig]:
    """One (frame, seed) run trained on the training actors, evaluated on the test actors;
    resumes a finished or interrupted run from its folder."""
    model = dataclasses.replace(base.model, frame=frame)
    cfg = dataclasses.replace(
        base, model=model, seed=seed, out=Path(base.out) / frame / f"seed{seed}", resume=True
    )
    res = train(cfg, eval_sequences=list(test_sequences))
    assert res.eval is not None
    return res.eval, res.seconds, cfg


def render_markdown(
    rows: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    mean_rows: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """``results.md``: one row per anchor frame, all seven metrics, mean ± std over seeds, then
    the no-image ``mean_rows``."""
    mean_rows = mean_rows or {}
    head = "| Anchor frame | " + " | ".join(f"{k} ({u})" for k, u in COLUMNS) + " |"
    lines = [
        f"# EgoPoseFormer-style refiner: anchors in L, M, F (preset `{meta['preset']}`)",
        "",
        f"Mean ± sample std over {meta['seeds']} seeds ({', '.join(map(str, meta['seed_list']))});"
        f" test actors {', '.join(meta['test_actors'])} ({meta['test_frames']} frames); "
        f"the same data, split, optimizer and steps for every frame. The paper reports "
        f"EgoPoseFormer (camera frame) at {PAPER_MPJPE['L']:.2f} mm MPJPE on its real data.",
        "",
        head,
        "|---|" + "---:|" * len(COLUMNS),
    ]
    for f in FRAMES:
        cells = [common.pm(rows[f]["metrics"][k]) for k, _ in COLUMNS]
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    lines += [common.mean_pose_line(r) for r in mean_rows.values()]
    lines += [common.gt_row(meta["gt_reference"]), ""]
    if mean_rows:
        lines += [common.mean_pose_note(mean_rows), ""]
    parts = {**rows, **mean_rows}
    lines += common.part_table("Anchor frame", parts, (*FRAMES, *mean_rows))
    return "\n".join([*lines, "", *common.footer(meta)])


def run(
    preset_name: str, out: Path, seeds: int | None = None, data: Path | None = None
) -> dict[str, Any]:
    """Runs the three frames over the seeds; returns the ``results.json`` content."""
    setup = common.prepare(preset_name, out, seeds, data, stages=3, presets=PRESETS)
    out, seed_list, timings, test_seqs = (
        setup.out,
        setup.seed_list,
        setup.timings,
        setup.test_sequences,
    )
    base = base_config(preset_name, setup.data_root, out, setup.test_actors)

    # 3. the frames x seeds
    common.log(f"[3/3] EgoPoseFormer-style in {list(FRAMES)} x seeds {seed_list}")
    results: dict[str, list[EvaluationResult]] = {}
    seconds: dict[str, list[float]] = {}
    configs: dict[str, Any] = {}
    for f in FRAMES:
        t0 = time.perf_counter()
        results[f], seconds[f] = [], []
        for seed in seed_list:
            res, sec, cfg = train_frame(base, f, seed, test_seqs)
            results[f].append(res)
            seconds[f].append(sec)
            configs[f] = {**to_dict(cfg), "seed": None, "out": str(Path(cfg.out).parent)}
            common.log(f"      {f} seed {seed}: MPJPE {res['MPJPE']:.2f} mm ({sec:.1f} s)")
        timings[f"frame {f} (train + test evaluation)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    mean_rows, mean_results = common.mean_pose_rows(base, setup.train_sequences, test_seqs)
    timings["mean-pose rows (fit + test evaluation)"] = time.perf_counter() - t0
    rows: dict[str, dict[str, Any]] = {}
    for f, rs in results.items():
        rows[f] = {
            "seeds": seed_list,
            "metrics": common.metric_stats(rs),
            "per_part": common.part_stats(rs),
            "seconds": seconds[f],
            "config": configs[f],
        }
    first = results["L"][0]
    scored = [r for rs in results.values() for r in rs] + list(mean_results.values())
    if any(r.num_frames != first.num_frames for r in scored):
        raise RuntimeError("rows were scored on different test frames")
    meta = setup.meta(
        test_frames=first.num_frames, paper_MPJPE=PAPER_MPJPE, gt_reference=first.gt_reference
    )
    doc = {**rows, **mean_rows, "meta": meta}
    md = render_markdown(rows, meta, mean_rows)
    common.write_results(out, doc, md)
    common.log(md)
    common.log(f"wrote {out / 'results.md'}, {out / 'results.json'}")
    return doc


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return common.main(__doc__, run, argv, presets=PRESETS)


if __name__ == "__main__":
    main()
