"""benchmarks/bench_cameras.py runs end to end on a few points (numbers, not speed): every row
it promises is printed with its ratios. Eager only: the compiled rows compile for minutes on
2 cores (their kernels' equality is tests/test_cameras_compiled.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_cameras.py"
MODELS = ("OCam", "DoubleSphere", "EUCM")


def test_prints_every_row() -> None:
    args = [sys.executable, str(BENCH), "--n", "2000", "--repeats", "1", "--threads", "1"]
    out = subprocess.run([*args, "--no-compile"], capture_output=True, text=True, check=True)
    ops = ["project", "unproject", "project fwd+bwd", "memory copy", "pixel_rays 1024^2"]
    ops += [f"{m} {op}" for m in MODELS for op in ("project", "unproject")]
    for text in [*ops, "ours/kornia", "ours/copy", "round-trip ray error", "  110 "]:
        assert text in out.stdout, text
    assert "compiled" not in out.stdout
