"""benchmarks/bench_metrics.py and bench_io.py run end to end at tiny sizes and print every row
they promise, with the checks they make against their peers."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def run(script: str, *args: str) -> str:
    proc = subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def test_bench_metrics_times_every_metric_and_agrees_with_its_peer() -> None:
    out = run("bench_metrics.py", "--frames", "2000", "--chunk", "1000", "--seq-len", "100")
    names = ["mpjpe", "pa_mpjpe", "pa_mpjpe (svd peer)", "pck", "pck_auc", "jitter", "jerk"]
    names += ["npp", "mpe", "foot_sliding"]
    for name in names:
        row = re.search(rf"^  {re.escape(name)}\s+([\d.]+) ms\s+([\d,]+) frames/s$", out, re.M)
        assert row is not None, name
        assert float(row.group(1)) >= 0
    diff = re.search(r"pa_mpjpe vs svd peer: max \|difference\| (\S+) m", out)
    assert diff is not None and float(diff.group(1)) < 1e-5
    assert "Evaluator update+compute on 1,000 frames" in out


def test_bench_io_reads_the_same_arrays_as_the_naive_loader() -> None:
    # the script asserts that FrameDataset and the naive per-frame reader give equal arrays
    # (joints, 2D joints, tracked poses, images) before it times them
    out = run("bench_io.py", "--sequences", "1", "--actions", "1", "--frames", "40")
    out += run("bench_io.py", "--size", "32", "--window", "4", "--windows", "5", "--frames", "12")
    for label in ("without images", "with images", "with images, cache"):
        rows = re.findall(rf"^{re.escape(label)}\s*: FrameDataset\s+(\d+) frames/s", out, re.M)
        assert len(rows) == 2 and all(int(r) > 0 for r in rows), label


def test_bench_io_refuses_actions_shorter_than_a_window() -> None:
    proc = subprocess.run(
        [sys.executable, str(BENCH / "bench_io.py"), "--frames", "30"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2 and "spans 39" in proc.stderr


def test_bench_synth_prints_every_stage_and_both_renderers() -> None:
    out = run(
        "bench_synth.py",
        *("--actors", "2", "--actions", "1", "--frames", "4:5", "--resolution", "32"),
        *("--workers", "1", "--per-action", "2", "--action-frames", "4:5"),
    )
    for stage in (
        "kit (FK, solids, rays, head hits)",
        "motion draw(s)",
        "room (+ the sequence's motions)",
        "arrays (FK, poses, projections)",
        "visibility (all frames, both views)",
        "render both views",
        "render both views, reference",
        "JPEG both views",
        "mesh renderer + visibility (before)",
    ):
        row = re.search(rf"{re.escape(stage)}\s+([\d.]+)$", out, re.M)
        assert row is not None and float(row.group(1)) > 0, stage
    assert re.search(r"renderer: reference / new [\d.]+x", out)
    assert re.search(r"per action total\s+[\d.]+\s+\(before\s+[\d.]+\): [\d.]+x", out)
    ds = re.search(r"(\d+) stereo frames in [\d.]+ s = ([\d.]+) frames/s", out)
    assert ds is not None and int(ds.group(1)) >= 8 and float(ds.group(2)) > 0
