"""``egogeom show DIR --sequence S --action A --frame K --out image.png``: draw one sample.

Both fisheye images with the projected skeleton (visible joints filled, occluded ones hollow)
and a 3D view of the skeleton, the floor and the frames L, R, M, F
(:func:`egogeom.viz.sample.draw_sample`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run", "HELP"]

HELP = "draw a dataset sample: both fisheye views with the skeleton and a 3D view"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="dataset root (FRAME layout)")
    parser.add_argument("--sequence", help="sequence folder (default: the first)")
    parser.add_argument("--action", help="action folder (default: the sequence's first)")
    parser.add_argument("--frame", type=int, default=0, help="frame index (default 0)")
    parser.add_argument(
        "--out", type=Path, required=True, help="image file to write (.png, .pdf, ...)"
    )
    parser.add_argument(
        "--no-images", action="store_true", help="draw the joints without the JPEG frames"
    )
    parser.add_argument(
        "--dpi", type=int, default=130, help="resolution of the saved figure (default 130)"
    )


def run(args: argparse.Namespace) -> int:
    from egogeom.io.files import DatasetError
    from egogeom.viz.sample import draw_sample

    try:
        draw_sample(
            args.path,
            args.sequence,
            args.action,
            args.frame,
            out=args.out,
            images=not args.no_images,
            dpi=args.dpi,
        )
    except (DatasetError, ValueError, KeyError) as err:
        print(f"egogeom show: error: {err}")
        return 2
    print(f"wrote {args.out}")
    return 0
