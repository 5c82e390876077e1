"""`make demo`: the project's main job on embedded defaults.

Until the learners land (the monocular frame ablation, issue 5), the demo runs the geometry
quickstart. It takes ``--out DIR`` so the Makefile interface stays stable.
"""

from __future__ import annotations

import argparse
import runpy
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runpy.run_path(str(Path(__file__).with_name("quickstart.py")), run_name="__main__")


if __name__ == "__main__":
    main()
