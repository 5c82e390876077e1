"""`make demo`: the project's main job on embedded defaults.

Runs the monocular frame ablation (issue 5, ``examples/monocular_frame_ablation.py``) with the
``cpu`` preset: synthetic data (generated once under ``data/ablation-cpu``, then reused),
cross-training caching of the monocular first stage, refiners in L, M, F, L+ and F+ over three
seeds, and the paper-style table. Takes ``--out DIR`` (the Makefile's ``DEMO_OUT``).
"""

from __future__ import annotations

import argparse
import runpy
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    ablation = runpy.run_path(str(Path(__file__).with_name("monocular_frame_ablation.py")))
    ablation["main"](["--preset", "cpu", "--out", str(args.out)])


if __name__ == "__main__":
    main()
