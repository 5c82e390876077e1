"""examples/quickstart.py runs end to end and prints what it promises."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "quickstart.py"


def test_quickstart_runs() -> None:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE)], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    # the fisheye round trip past 90 degrees, to rounding
    rows = re.findall(r"^\s+([\d.]+) -> u =\s+([\d.]+)\s+error (\S+)\s+valid=(\w+)$", out, re.M)
    assert [float(r[0]) for r in rows] == [0.0, 45.0, 89.0, 91.0, 100.0]
    assert all(float(r[2]) < 1e-9 and r[3] == "True" for r in rows)
    # the 2.5D -> 3D step recovers the joint it was given
    got = re.search(
        r"recovered joint \[\[(\S+), (\S+), (\S+)\]\] \(true \[\[(\S+), (\S+), (\S+)\]\]\)", out
    )
    assert got is not None
    values = [float(v) for v in got.groups()]
    assert all(abs(a - b) < 1e-6 for a, b in zip(values[:3], values[3:], strict=True))
