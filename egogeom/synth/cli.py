"""``egogeom synth``: generate a synthetic egocentric dataset in the FRAME layout.

::

    egogeom synth --out data/tiny --preset tiny --seed 0
    egogeom synth --out data/small --preset small --seed 0 --workers 8
    egogeom synth --out data/paper --preset paper --seed 0 --shard 3/16   # one job of an array

Deterministic from ``--seed``; rerunning the same command resumes (finished actions are kept);
shards of one configuration write disjoint actions and identical ``meta`` folders, so their
outputs merge by copying folders into one root. See ``docs/data.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "run", "HELP"]

HELP = "generate a synthetic egocentric dataset in the FRAME layout"


def _frames(text: str) -> tuple[int, int]:
    """``"60"`` or ``"40:80"`` -> (min, max)."""
    try:
        parts = [int(p) for p in text.split(":")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected N or MIN:MAX, got {text!r}") from err
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected N or MIN:MAX, got {text!r}")
    return parts[0], parts[1]


def _out(text: str) -> Path:
    if not text.strip():  # Path("") is the current folder: never write there by accident
        raise argparse.ArgumentTypeError("expected a folder path, got an empty string")
    return Path(text)


def _shard(text: str) -> tuple[int, int]:
    from egogeom.synth.plan import parse_shard

    try:
        return parse_shard(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from egogeom.synth.presets import PRESETS

    sizes = "; ".join(
        f"{p.name}: {p.n_actors} actors x {p.sessions} sessions x {p.actions} actions of "
        f"{p.frames[0]}-{p.frames[1]} frames at {p.resolution} px"
        for p in PRESETS.values()
    )
    parser.add_argument("--out", type=_out, required=True, help="dataset root to write (or resume)")
    parser.add_argument(
        "--preset", choices=sorted(PRESETS), default="tiny", help=f"dataset size ({sizes})"
    )
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument(
        "--resolution", type=int, help="image size in pixels (square), overrides the preset"
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="processes rendering actions in parallel (default 1)"
    )
    parser.add_argument(
        "--shard",
        type=_shard,
        default=(0, 1),
        metavar="K/N",
        help="generate only actions i with i %% N == K",
    )
    group = parser.add_argument_group("preset overrides")
    group.add_argument("--actors", type=int, help="number of actors")
    group.add_argument("--sessions", type=int, help="sequences per actor")
    group.add_argument("--actions", type=int, help="actions per sequence")
    group.add_argument("--frames", type=_frames, metavar="N|MIN:MAX", help="frames per action")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from egogeom.synth.generate import generate_dataset
    from egogeom.synth.presets import get_preset

    try:
        preset = get_preset(
            args.preset,
            resolution=args.resolution,
            n_actors=args.actors,
            sessions=args.sessions,
            actions=args.actions,
            frames=args.frames,
        )
        report = generate_dataset(
            args.out,
            preset,
            args.seed,
            workers=args.workers,
            shard=args.shard,
            progress=not args.no_progress,
        )
    except (ValueError, FileExistsError) as err:
        print(f"egogeom synth: error: {err}", file=sys.stderr)
        return 2
    shard = "" if args.shard[1] == 1 else f" (shard {args.shard[0]}/{args.shard[1]})"
    print(
        f"{args.out}{shard}: {report.n_planned} actions, {report.n_skipped} already done, "
        f"{report.n_generated} generated, {report.frames} frames in {report.seconds:.1f} s "
        f"({report.frames_per_second:.1f} frames/s)"
    )
    return 0
