"""benchmarks/bench_inference.py: the row registry, the streaming inputs, the timing of a step
(numbers, not speed), and a failing compile reported in its row instead of raising."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest
import torch
from torch import nn

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_inference.py"


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(BENCH))


def test_registry_has_frame_and_egowholebody_and_refuses_duplicates(bench) -> None:
    entries = bench["ENTRIES"]
    assert list(entries)[:2] == ["frame", "egowholebody"]
    with pytest.raises(ValueError, match="already registered"):
        bench["register_entry"](bench["BenchEntry"]("frame", lambda c, d: None))


def test_stream_is_batch_one_stereo_with_rigid_poses(bench) -> None:
    steps = bench["stream"](3, (32, 16), torch.device("cpu"))
    img, T = steps[2]
    assert img.shape == (1, 2, 3, 16, 32) and img.dtype == torch.uint8
    R = T[0, :3, :3]
    torch.testing.assert_close(R @ R.T, torch.eye(3), atol=1e-6, rtol=0)
    assert not torch.equal(steps[0][1], steps[2][1])  # the head moves


def test_measure_gives_ordered_latencies_and_reports_compile_failures(bench) -> None:
    class Step(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lin = nn.Linear(4, 4)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.lin(x)

    built = bench["Built"](Step(), [(torch.randn(1, 4),)], 20)
    r = bench["measure"](built, torch.device("cpu"), 5, 1, False, 0)
    assert 0 < r["median_ms"] <= r["p90_ms"] and r["compile_s"] == 0

    class Broken(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            raise RuntimeError("no kernel for this")

    bad = bench["Built"](Broken(), [(torch.randn(1, 4),)], 0)
    r = bench["measure"](bad, torch.device("cpu"), 5, 1, True, 60)
    assert "error" in r and r["error"].startswith("compile failed")


def test_frame_row_builds_a_streaming_step_at_the_cpu_configuration(bench) -> None:
    built = bench["build_frame"]("cpu", torch.device("cpu"))
    assert built.params > 0 and len(built.inputs) == 32
    with torch.no_grad():
        y = built.module(*built.inputs[0])
    assert y.shape == (1, 15, 3) and torch.isfinite(y).all()
