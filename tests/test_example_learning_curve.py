"""examples/learning_curve.py end to end on the ``tiny`` preset (runs in CI): one point per
training-actor count with the first stage and the mean-pose rows, nested training sets, the same
optimizer steps at every count, runs in two processes, the files and resume."""

from __future__ import annotations

import json
import math
import runpy
from pathlib import Path

import pytest

from egogeom.io import actor_of
from egogeom_models.training import load_checkpoint

# Slow (make test-all, CI): the example generates data and trains each point.
pytestmark = pytest.mark.slow

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "learning_curve.py"
MEAN_ROWS = ("mean pose (L)", "mean pose (F)")


@pytest.fixture(scope="module")
def curve(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("curve")
    mod = runpy.run_path(str(EXAMPLE))
    argv = ["--preset", "tiny", "--out", str(tmp / "out"), "--data", str(tmp / "data")]
    doc = mod["main"]([*argv, "--jobs", "2"])
    return tmp, doc, mod, argv


def test_points_rows_and_files(curve) -> None:
    tmp, doc, _, _ = curve
    on_disk = json.loads((tmp / "out" / "results.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    assert [k for k in on_disk if k != "meta"] == ["1", "2"]
    test_actors = set(on_disk["meta"]["test_actors"])
    seen = []
    for n in ("1", "2"):
        r = on_disk[n]
        assert r["train_actors"] == int(n)
        actors = {actor_of(s) for s in r["train_sequences"]}
        assert len(actors) == int(n) and not actors & test_actors
        seen.append(actors)
        first = r["first stage"]["metrics"]["MPJPE"]
        assert all(math.isfinite(v) and v > 0 for v in first["values"])
        for key in MEAN_ROWS:
            assert math.isfinite(r[key]["metrics"]["MPJPE"]["mean"])
            assert sorted(r[key]["fitted_on"]) == sorted(r["train_sequences"])
        assert r["ratio_to_mean_pose_L"] == pytest.approx(
            first["mean"] / r["mean pose (L)"]["metrics"]["MPJPE"]["mean"]
        )
    assert seen[0] < seen[1]  # nested training sets
    md = (tmp / "out" / "results.md").read_text()
    assert "| training actors | training frames | first stage | mean pose (L)" in md
    assert (tmp / "out" / "learning_curve.png").stat().st_size > 1000


def test_same_steps_at_every_count_and_runs_saw_their_actors_only(curve) -> None:
    tmp, doc, _, _ = curve
    steps = doc["meta"]["steps"]
    assert steps == 12
    for n in ("1", "2"):
        blob = load_checkpoint(tmp / "out" / "runs" / f"n{n}" / "seed0" / "checkpoints" / "last.pt")
        assert blob["progress"]["global_step"] == steps
        assert sorted(blob["extra"]["train_sequences"]) == sorted(doc[n]["train_sequences"])


def test_rerun_resumes_and_gives_the_same_numbers(curve) -> None:
    tmp, doc, mod, argv = curve
    again = mod["main"](argv)  # one process this time: the finished runs are reused
    for n in ("1", "2"):
        assert again[n]["first stage"]["metrics"] == doc[n]["first stage"]["metrics"]
    with pytest.raises(SystemExit):
        mod["main"]([*argv, "--jobs", "x"])


def test_epochs_count_the_mirrored_views_so_the_schedule_ends_with_the_steps(curve) -> None:
    # with mirrored right views an epoch holds twice the windows; counting only the left ones
    # made the cosine schedule span twice the run's steps (it stopped with the lr still high)
    import dataclasses
    import sys

    tmp, _, mod, _ = curve
    sys.path.insert(0, str(EXAMPLE.parent))
    import _common as common

    from egogeom.io import list_sequences
    from egogeom_models.data import build_dataset

    root = tmp / "data"  # --data: the dataset root itself
    base = mod["base_config"]("tiny", root, tmp / "sched", ())
    base = dataclasses.replace(base, data=dataclasses.replace(base.data, mirror_right=True))
    seqs = list_sequences(root)[:2]
    items = len(build_dataset(base.data, seqs, images=False, train=True))
    assert common.count_windows(base, seqs, train=True) == items
    assert common.count_windows(base, seqs) == items // 2
    steps = 7
    cfg = mod["run_config"](base, steps, items, 2, 0)
    per_epoch = items // base.optim.batch_size
    assert steps <= cfg.optim.epochs * per_epoch < steps + per_epoch
    assert cfg.max_steps == steps
