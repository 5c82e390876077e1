"""``egogeom view DATA [--run PATH ...] [--sequence S] [--action A] [--port 8080]``: one action in
an interactive 3D viewer in the browser (:mod:`egogeom.viz.viewer`, docs/viewer.md).

``--run`` (repeatable) adds a prediction source: a predictions ``.npz``
(:mod:`egogeom.viz.predictions`), or what an installed loader reads (``egogeom_models``: a run
folder, a checkpoint, a cache folder). ``--headless-screenshot PATH [--frame N]`` renders one
frame in headless Chromium, writes a PNG and exits.
"""

from __future__ import annotations

import argparse
import sys
import time
from importlib.util import find_spec
from pathlib import Path

__all__ = ["add_arguments", "run", "HELP"]

HELP = "interactive 3D viewer of an action in the browser (viser)"


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 1280x800, got {text!r}"
        ) from err
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"expected at least 64x64, got {text!r}")
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="dataset root (FRAME layout)")
    parser.add_argument(
        "--run",
        type=Path,
        action="append",
        default=[],
        help="prediction source (repeatable): predictions .npz, run folder, checkpoint or cache",
    )
    parser.add_argument("--sequence", help="sequence folder (default: the first)")
    parser.add_argument("--action", help="action folder (default: the sequence's first)")
    parser.add_argument(
        "--port",
        type=int,
        help="port (default 8080, for a headless screenshot any free one; 0: any free)",
    )
    parser.add_argument(
        "--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)"
    )
    parser.add_argument("--fps", type=float, default=30.0, help="playback speed (default 30)")
    parser.add_argument(
        "--headless-screenshot",
        type=Path,
        metavar="PATH",
        help="render one frame in headless Chromium, write a PNG to PATH and exit",
    )
    parser.add_argument("--frame", type=int, default=0, help="frame shown first (default 0)")
    parser.add_argument(
        "--size", type=_size, default=(1280, 800), help="screenshot size WxH (default 1280x800)"
    )


def run(args: argparse.Namespace) -> int:
    from egogeom.io import FrameReader
    from egogeom.viz.action_scene import load_action_scene, pick_action
    from egogeom.viz.predictions import open_sources
    from egogeom.viz.viewer import headless_screenshot, import_viser, start_viewer

    try:  # fail before any loading when the extra is missing: one line, exit code 2
        import_viser()
        if args.headless_screenshot is not None and find_spec("playwright") is None:
            raise ImportError('--headless-screenshot needs playwright: pip install -e ".[view]"')
    except ImportError as err:
        print(f"egogeom view: error: {err}", file=sys.stderr)
        return 2
    reader = FrameReader(args.path)
    seq, act = pick_action(reader, args.sequence, args.action)
    n = reader.n_frames(seq, act)
    if not 0 <= args.frame < n:
        raise ValueError(f"--frame: expected 0 <= frame < {n} ({seq}/{act}), got {args.frame}")
    sources = open_sources(args.run, args.path, seq, act, n, reader.meta(seq).joint_set())
    scene = load_action_scene(args.path, seq, act, sources)
    port = args.port if args.port is not None else 0 if args.headless_screenshot else 8080
    viewer = start_viewer(scene, host=args.host, port=port, frame=args.frame, fps=args.fps)
    try:
        if args.headless_screenshot is not None:
            out = headless_screenshot(viewer, args.headless_screenshot, size=args.size)
            print(f"wrote {out}")
            return 0
        names = ", ".join(t.name for t in scene.tracks)
        print(f"{seq}/{act} ({n} frames; {names}) at {viewer.url}  (Ctrl-C stops)", flush=True)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
