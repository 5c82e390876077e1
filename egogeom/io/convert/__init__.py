"""``egogeom convert``: another dataset's recordings written in the FRAME layout.

Every learner of ``egogeom_models`` reads the FRAME layout (:class:`~egogeom.io.FrameDataset`);
a converted dataset trains unchanged. The converter maps the source's axes and units to this
library's (docs/formats.md), recomputes the camera-frame and 2D joints from the converted world
joints, poses and cameras (so that ``egogeom check`` holds to its tight default tolerances), and
measures how far the source's own camera-frame and 2D joints are from them: an action whose
stored joints disagree beyond a tolerance is refused rather than written with a wrong axis map.

Names: each source character becomes an actor (``actorNN``, in sorted order), each of its
recording set-ups a sequence (``actorNN_seqK``) and each motion an action; ``convert.json`` at
the output root records the mapping and the measured errors. Every sequence's metadata and every
action is written atomically; a rerun skips what is complete (resume).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from egogeom.io.convert.egobody3m import convert_egobody3m
from egogeom.io.convert.sceneego import convert_sceneego, up_rotation
from egogeom.io.convert.unrealego import convert_unrealego

__all__ = [
    "convert_unrealego",
    "convert_sceneego",
    "convert_egobody3m",
    "up_rotation",
    "FORMATS",
    "add_arguments",
    "run",
]

FORMATS = ("unrealego", "sceneego", "egobody3m")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--from", dest="fmt", choices=FORMATS, required=True, help="source format")
    parser.add_argument("src", type=Path, help="the source dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="FRAME-layout root to write")
    parser.add_argument(
        "--calibration",
        type=Path,
        help="the source's camera calibration (UnrealEgo: fisheye_calibration_UEP.json; "
        "SceneEgo: fisheye.calibration_05_08.json; EgoBody3M has none: its cameras are fitted)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=1e-3,
        help="largest allowed error of the stored camera-frame joints, metres (default 1e-3)",
    )
    parser.add_argument(
        "--up",
        default="auto",
        help="SceneEgo: the mocap frame's up axis (+x ... -z; default auto: from the bodies)",
    )
    parser.add_argument(
        "--floor-height",
        type=float,
        default=None,
        help="SceneEgo: the floor's height along up in the source frame, metres "
        "(default: the lowest toe height seen)",
    )
    parser.add_argument(
        "--cameras",
        type=int,
        nargs=2,
        default=(0, 3),
        metavar=("LEFT", "RIGHT"),
        help="EgoBody3M: the cameras written as the left and right views (default 0 3: the two "
        "that look down at the body)",
    )
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        metavar=("W", "H"),
        help="EgoBody3M: the cameras' image size when the images are absent",
    )
    parser.add_argument(
        "--fit-tolerance",
        type=float,
        default=0.05,
        help="EgoBody3M: largest RMS reprojection error of a fitted camera, px (default 0.05)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if args.fmt in ("unrealego", "sceneego") and args.calibration is None:
        raise ValueError(f"--calibration: required for --from {args.fmt}")
    if args.fmt == "egobody3m":
        record = convert_egobody3m(
            args.src,
            args.out,
            cameras=tuple(args.cameras),
            image_size=tuple(args.image_size) if args.image_size else None,
            tolerance_px=args.fit_tolerance,
            progress=not args.no_progress,
        )
    elif args.fmt == "unrealego":
        record = convert_unrealego(
            args.src,
            args.out,
            args.calibration,
            tolerance_m=args.tolerance,
            progress=not args.no_progress,
        )
    else:
        record = convert_sceneego(
            args.src,
            args.out,
            args.calibration,
            up=args.up,
            floor_height=args.floor_height,
            tolerance_m=args.tolerance,
            progress=not args.no_progress,
        )
    acts = record["actions"].values()
    frames = sum(a["n_frames"] for a in acts)
    summary = f"{args.out}: {len(record['actions'])} actions, {frames} frames from {args.fmt}"
    if args.fmt == "unrealego":
        worst3 = max((a["pts3d_error_m"] for a in acts), default=0.0)
        worst2 = max((a["pts2d_error_px"] for a in acts), default=0.0)
        summary += (
            f"; stored camera-frame joints within {worst3:.2g} m, stored 2D joints within "
            f"{worst2:.3g} px of the converted ones"
        )
    elif args.fmt == "egobody3m":
        fits = [c["rms_px"] for q in record["sequences"].values() for c in q["cameras"].values()]
        worst2 = max((a["pts2d_error_px"] for a in acts), default=0.0)
        summary += (
            f"; cameras fitted to {max(fits):.2g} px RMS, stored 2D joints within {worst2:.3g} px "
            "of the converted ones"
        )
    else:
        worst = max((a["pose_error_m"] for a in acts), default=0.0)
        ups = sorted({a["up"] for a in acts})
        summary += f"; up {'/'.join(ups)}, camera poses within {worst:.2g} m of the joints"
    print(summary + " (convert.json)")
    return 0
