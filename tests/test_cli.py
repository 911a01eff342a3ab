"""The rovlib command: output against closed forms, and one-line errors for a user's mistakes."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rovlib.cli import main
from rovlib.calibration.geometry import paper_camera


ROOT = Path(__file__).resolve().parents[1]


def rovlib_command():
    return str(Path(sys.executable).with_name("rovlib"))


def entry_points() -> list[list[str]]:
    """Every way of starting the command: ``python -m rovlib``, ``python -m rovlib.cli`` and the
    ``rovlib`` console script installed next to this Python, if there is one."""
    points = [[sys.executable, "-m", "rovlib"], [sys.executable, "-m", "rovlib.cli"]]
    script = shutil.which("rovlib", path=str(Path(sys.executable).parent))
    if script:
        points.append([script])
    return points


def entry_point_name(command: list[str]) -> str:
    return " ".join([Path(command[0]).name, *command[1:]])


def run_entry_point(command: list[str], *args: str) -> subprocess.CompletedProcess:
    # this checkout's rovlib, also for a console script that belongs to another (editable) install
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    return subprocess.run([*command, *args], capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=120)


@pytest.mark.slow
@pytest.mark.parametrize("command", entry_points(), ids=entry_point_name)
def test_every_entry_point_prints_the_usage(command):
    result = run_entry_point(command, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage: rovlib")
    for subcommand in ("geometry", "calibrate", "simulate", "odometry", "experiment", "live"):
        assert subcommand in result.stdout
    assert "Traceback" not in result.stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", entry_points(), ids=entry_point_name)
@pytest.mark.parametrize("args", [["--bogus"], ["frobnicate"],
                                  ["geometry", "--distance", "0.2:0.6", "--speed", "fast"]])
def test_every_entry_point_rejects_a_bad_argument_in_one_line(command, args):
    result = run_entry_point(command, *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rovlib") and ": error: " in lines[0], \
        result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""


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


@pytest.mark.slow
def test_console_script_runs():
    result = run_entry_point([rovlib_command()], "geometry", "--distance", "1.5", "--speed", "0.2")
    assert result.returncode == 0, result.stderr
    assert "max_baseline_mm" in result.stdout


@pytest.mark.slow
@pytest.mark.parametrize("args, named", [
    (["geometry", "--distance=-1:0.6", "--speed", "0.5"], "distance"),
    (["geometry", "--distance", "0.2:0.6", "--speed", "0.5", "--focal-mm", "0"], "focal length"),
    (["geometry", "--distance", "0.6:0.2", "--speed", "0.5"], "reversed"),
    (["geometry", "--distance", "0.2:0.6", "--speed", "0.5", "--tilts", "85"], "horizon"),
])
def test_user_mistakes_print_one_line_and_exit_2(args, named):
    result = run_entry_point([rovlib_command()], *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rovlib: error:") and named in lines[0]
    assert result.stdout == ""
