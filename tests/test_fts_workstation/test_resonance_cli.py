"""``fts-client resonance`` in-process (issue 15 item 5): the table it writes is one the AUTO shaper reads, the PNGs
are PNGs, and every bad argument is one line naming the option with exit code 2, before anything is computed or
written."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fts_workstation import resonance as cli
from fts_workstation.client import main
from server.sim import resonance as rs

QUICK = ["resonance", "--quick", "--payload", "none"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """One quick unloaded run writing a table and the plots (the measurement is the slow part: do it once)."""
    out = tmp_path_factory.mktemp("resonance")
    table = out / "modes.json"
    # A table file that already holds both payloads: running one must keep the other.
    other = rs.mode_table(np.radians([40.0, 100.0]), np.radians([-120.0, -40.0]), "fts")
    table.write_text(json.dumps({"none": other.to_dict() | {"payload": "none"}, "fts": other.to_dict()}),
                     encoding="utf-8")
    text = io.StringIO()
    with contextlib.redirect_stdout(text):  # capsys is per test, this fixture per module
        assert main([*QUICK, "--write", str(table), "--plots", str(out / "plots")]) == 0
    return out, text.getvalue()


def test_the_written_table_is_read_by_the_mode_table_reader(quick_run: tuple[Path, str]) -> None:
    out, _ = quick_run
    raw = json.loads((out / "modes.json").read_text(encoding="utf-8"))
    table = rs.ModeTable.from_dict(raw["none"])
    assert table.payload == "none" and table.shoulder_yaw == 0.0
    assert np.degrees(table.shoulder_pitch) == pytest.approx(cli.QUICK_SHOULDER_DEG)
    assert np.degrees(table.elbow_pitch) == pytest.approx(cli.QUICK_ELBOW_DEG)
    linear = rs.mode_table(table.shoulder_pitch, table.elbow_pitch, "none")
    assert table.freq_hz == pytest.approx(linear.freq_hz, rel=0.02)  # measured, and close to the linearised
    assert not np.array_equal(table.freq_hz, linear.freq_hz), "--method measured writes the measured table"
    # The payload not run is kept as it was, and the lookup the AUTO shaper does works on the result.
    assert raw["fts"] == rs.mode_table(table.shoulder_pitch, table.elbow_pitch, "fts").to_dict()
    assert 0.3 < table.lookup(math.radians(60), math.radians(-80)) < 1.0


def test_both_methods_are_printed_side_by_side(quick_run: tuple[Path, str]) -> None:
    _, text = quick_run
    assert "linear Hz" in text and "measured Hz" in text and "diff %" in text
    rows = [line.split() for line in text.splitlines() if line.strip().startswith(("40.0", "100.0"))]
    assert len(rows) == 4
    for row in rows:
        linear, measured, diff = float(row[2]), float(row[4]), float(row[7])
        assert diff == pytest.approx(100 * (measured / linear - 1), abs=0.02)


def test_the_plots_are_valid_pngs(quick_run: tuple[Path, str]) -> None:
    plots = quick_run[0] / "plots"
    for name in ("first_mode_none.png", "residual_none.png"):
        path = plots / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        with Image.open(path) as image:
            image.verify()
        with Image.open(path) as image:
            assert image.format == "PNG" and image.width >= 600 and image.height >= 400


def test_the_linear_method_writes_the_linearised_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table = tmp_path / "modes.json"
    assert main([*QUICK, "--method", "linear", "--write", str(table)]) == 0
    written = rs.ModeTable.from_dict(json.loads(table.read_text(encoding="utf-8"))["none"])
    linear = rs.mode_table(written.shoulder_pitch, written.elbow_pitch, "none")
    np.testing.assert_array_equal(written.freq_hz, linear.freq_hz)
    assert "wrote the linear table (none)" in capsys.readouterr().out


def test_the_theoretical_residual_is_zero_at_the_design_frequency_and_grows_off_it() -> None:
    mode = rs.Mode(0.6, 0.05)
    curves = cli.theory_residuals(mode, errors=(-0.3, 0.0, 0.3))
    for name, values in curves.items():
        assert values[1] < (0.06 if name == "ei" else 1e-6), name  # EI leaves its 5 % tolerance by design
        assert values[0] > values[1] and values[2] > values[1], name


@pytest.mark.parametrize(("argv", "message"), [
    (["--shoulder-pitch", "10", "200"], "--shoulder-pitch: 200 deg outside the joint's limits"),
    (["--elbow-pitch", "-90", "30"], "--elbow-pitch: 30 deg outside the joint's limits"),
    (["--elbow-pitch", "-90"], "--elbow-pitch: a mode table needs at least 2 angles, got 1"),
    (["--shoulder-pitch", "40", "40", "70"], "--shoulder-pitch: 40 given twice"),
    (["--shoulder-pitch", "40", "nan"], "--shoulder-pitch: every angle must be a finite number"),
    (["--at", "40", "-200"], "--at elbow -200 deg: outside the joint's limits"),
    (["--sim-residual"], "--sim-residual draws into the residual plot"),
    (["--step-rate", "-1", "--plots", "PLOTS"], "--step-rate -1"),
    (["--write", "NOWHERE/modes.json"], "no such directory"),
])
def test_bad_arguments_are_one_line_naming_the_option_and_exit_2(
        argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.replace("PLOTS", str(tmp_path / "plots")).replace("NOWHERE", str(tmp_path / "missing")) for a in argv]
    assert main(["resonance", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fts-client resonance: ") and message in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == [], "nothing created"


@pytest.mark.parametrize(("argv", "option"), [
    (["--payload", "moon"], "--payload"),
    (["--elbow-pitch"], "--elbow-pitch"),
    (["--shoulder-pitch", "ten", "twenty"], "--shoulder-pitch"),
    (["--at", "40"], "--at"),
    (["--method", "guess"], "--method"),
])
def test_malformed_arguments_are_argparse_errors_with_exit_2(argv: list[str], option: str,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["resonance", *argv])
    assert exc.value.code == 2
    assert option in capsys.readouterr().err


def test_a_file_that_is_not_a_mode_table_is_not_overwritten(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "notes.json"
    path.write_text('{"none": {"payload": "none"}}', encoding="utf-8")
    assert main([*QUICK, "--write", str(path)]) == 2
    assert "not a mode table" in capsys.readouterr().err
    assert path.read_text(encoding="utf-8") == '{"none": {"payload": "none"}}'


def test_the_default_grid_is_the_committed_tables_and_in_the_joint_limits() -> None:
    model = rs.payload_model("none")
    parser = argparse.ArgumentParser()
    cli.configure(parser)
    helps = {action.dest: action.help or "" for action in parser._actions}
    for joint, grid in (("rms_shoulder_pitch", rs.TABLE_SHOULDER_DEG), ("rms_elbow_pitch", rs.TABLE_ELBOW_DEG)):
        lo, hi = np.degrees(model.jnt_range[model.joint(joint).id])
        assert all(lo <= v <= hi for v in grid)
        assert " ".join(f"{v:g}" for v in grid) in helps[joint.removeprefix("rms_")], "the help says the default"
