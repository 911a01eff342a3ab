"""The rovlib command: output against closed forms, and one-line errors for a user's mistakes."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rovlib.cli import main
from rovlib.geometry import paper_camera


def rovlib_command():
    return str(Path(sys.executable).with_name("rovlib"))


def test_geometry_table_untilted_row_matches_closed_form(capsys):
    assert main(["geometry", "--distance", "0.2:0.6", "--speed", "0.5", "--rate", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(out) if line.split()[:1] == ["tilt_deg"])
    first = out[header + 1].split()
    f_px = paper_camera().f_px
    assert float(first[0]) == 0
    assert float(first[1]) == pytest.approx(0.25 * 0.2 * 768 / f_px * 1e3, abs=0.1)  # mm
    assert float(first[2]) == pytest.approx(0.5 / (0.25 * 0.2 * 576 / f_px), abs=0.01)
    assert first[-1] == "no"


def test_console_script_runs():
    result = subprocess.run([rovlib_command(), "geometry", "--distance", "1.5", "--speed", "0.2"],
                            capture_output=True, text=True, check=True)
    assert "max_baseline_mm" in result.stdout


@pytest.mark.parametrize("args, named", [
    (["geometry", "--distance=-1:0.6", "--speed", "0.5"], "distance"),
    (["geometry", "--distance", "0.2:0.6", "--speed", "0.5", "--focal-mm", "0"], "focal length"),
    (["geometry", "--distance", "0.6:0.2", "--speed", "0.5"], "reversed"),
    (["geometry", "--distance", "0.2:0.6", "--speed", "0.5", "--tilts", "85"], "horizon"),
])
def test_user_mistakes_print_one_line_and_exit_2(args, named):
    result = subprocess.run([rovlib_command(), *args], capture_output=True, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rovlib: error:") and named in lines[0]
    assert result.stdout == ""
