"""One validation run of a first-stage preset: train on the first actors of a dataset, score on
the next ones, never read the rest (docs/results.md, "Capacity and the learning rate").

    python docs/experiments/validation_run.py DATA OUT --train 40 --val 7 \\
        [--preset cpu] [--set model.trunk.width=32 --set optim.lr=2e-3 --set seed=1]

Actors are taken in name order: ``[0, train)`` are trained on, ``[train, train + val)`` are the
validation actors; the dataset's last actors (a table's test actors) stay unread when
``train + val`` stops before them. ``--set`` replaces a field of the preset's config by a dotted
path (JSON values; strings as they are). Prints one JSON line: steps, seconds, MPJPE, the mean
pose (L) fitted on the training actors, and their ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))

import _common as common  # noqa: E402

from egogeom.io import actor_of, list_sequences  # noqa: E402
from egogeom_models.config.presets.monocular import preset  # noqa: E402
from egogeom_models.training import train  # noqa: E402


def replaced(obj: Any, path: list[str], text: str) -> Any:
    """``obj`` with the field at ``path`` set to ``text`` parsed like the field's value."""
    old = getattr(obj, path[0])
    if len(path) > 1:
        return dataclasses.replace(obj, **{path[0]: replaced(old, path[1:], text)})
    value = text if isinstance(old, str) else json.loads(text)
    return dataclasses.replace(obj, **{path[0]: tuple(value) if isinstance(old, tuple) else value})


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("data", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--train", type=int, required=True, help="number of training actors")
    ap.add_argument("--val", type=int, required=True, help="number of validation actors")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")
    args = ap.parse_args()
    seqs = list_sequences(args.data)
    actors = sorted({actor_of(s) for s in seqs})
    if args.train < 1 or args.val < 1 or args.train + args.val > len(actors):
        ap.error(f"--train + --val must fit the {len(actors)} actors, both at least 1")
    seen, held = set(actors[: args.train]), set(actors[args.train : args.train + args.val])
    train_seqs = [s for s in seqs if actor_of(s) in seen]
    val_seqs = [s for s in seqs if actor_of(s) in held]
    cfg = preset(args.preset)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=args.data), out=args.out)
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--set: expected PATH=VALUE, got {item!r}")
        cfg = replaced(cfg, key.split("."), value)
    t0 = time.perf_counter()
    res = train(cfg, train_sequences=train_seqs, eval_sequences=val_seqs)
    assert res.eval is not None
    rows, _ = common.mean_pose_rows(cfg, train_seqs, val_seqs, frames=("L",))
    mean_pose = rows["mean pose (L)"]["metrics"]["MPJPE"]["mean"]
    mpjpe = res.eval.metrics["MPJPE"]
    assert mpjpe is not None
    report = {
        "out": str(args.out),
        "train_actors": [min(seen), max(seen)],
        "val_actors": [min(held), max(held)],
        "val_frames": res.eval.num_frames,
        "steps": res.global_step,
        "seconds": round(time.perf_counter() - t0, 1),
        "MPJPE": mpjpe,
        "mean_pose_L": mean_pose,
        "ratio": mpjpe / mean_pose,
        "set": args.set,
    }
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
