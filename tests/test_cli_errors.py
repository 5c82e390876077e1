"""User errors at the command line: one line on stderr, exit code 2, nothing written first;
``--debug`` shows the traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from egogeom.cli import main


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def test_refused_seed_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d"
    assert main(["synth", "--preset", "tiny", "--seed", "-1", "--out", str(out)]) == 2
    assert "seed: expected an integer >= 0" in _one_line(capsys.readouterr().err)
    assert not out.exists()  # no synth.json to refuse a later --seed 0
    with pytest.raises(SystemExit) as e:  # argparse refuses it while parsing
        main(["synth", "--preset", "tiny", "--shard", "3/2", "--out", str(out)])
    assert e.value.code == 2 and not out.exists()


def test_empty_out_and_out_under_a_file_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["synth", "--preset", "tiny", "--out", ""])
    assert e.value.code == 2 and "empty string" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["synth", "--preset", "tiny", "--out", str(afile / "sub")]) == 2
    assert _one_line(capsys.readouterr().err).startswith("egogeom: error:")
    assert main(["synth", "--preset", "tiny", "--out", str(afile)]) == 2
    assert "not a folder" in _one_line(capsys.readouterr().err)
    with pytest.raises(OSError):
        main(["synth", "--preset", "tiny", "--out", str(afile / "sub"), "--debug"])


@pytest.mark.parametrize("flag", ["--px-tol", "--cc-tol", "--rigid-tol"])
@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_check_refuses_bad_tolerances(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str
) -> None:
    assert main(["check", str(tmp_path), flag, value]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("egogeom: error: " + flag[2:].replace("-", "_"))
