"""Every rovlib command that prints, run for real with its standard output a pipe whose reader
has already gone (``rovlib odometry ... | head -1`` once ``head`` has its line): it stops with
status 141, as ``seq`` or ``cat`` would, with nothing on standard error, and the files it was
asked to write are whole. The reader closes before the command starts, so every write fails:
``| head -1`` itself would be a race that the command usually wins."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

import identification_logs
from rovlib.control import vehicle_model
from rovlib.cli import PIPE_CLOSED

pytestmark = pytest.mark.slow  # each test here takes over 3 s under make test

ROOT = Path(__file__).resolve().parents[1]
CHESSBOARD = ROOT / "data" / "opencv_stereo_chessboard"
RIG = ROOT / "tests" / "data" / "real_rig" / "rovlib.yaml"


def commands(tmp: Path) -> dict[str, list[str]]:
    """The cheapest real run of each printing command (name: arguments)."""
    pairs = ["--left", str(CHESSBOARD / "left0[12].jpg"), "--right",
             str(CHESSBOARD / "right0[12].jpg")]
    flight = identification_logs.write(tmp / "flight.csv", seconds=120.0)  # a known plant's
    return {
        "geometry": ["geometry", "--distance", "0.2:0.6", "--speed", "0.2"],
        "calibrate": ["calibrate", "--left", str(CHESSBOARD / "left*.jpg"), "--right",
                      str(CHESSBOARD / "right*.jpg"), "--pattern", "9x6", "--square", "0.025",
                      "--out", str(tmp / "calib.yaml")],
        "detectors": ["detectors", "--list"],
        "simulate": ["simulate", "--scenario", "survey", "--duration", "0.2", "--out",
                     str(tmp / "recording")],
        "simulate --list": ["simulate", "--list"],
        "odometry": ["odometry", *pairs, "--calib", str(RIG), "--out", str(tmp / "odo.csv")],
        "experiment": ["experiment", "--table", "2", "--duration", "0.4", "--out",
                       str(tmp / "table2.csv")],
        "cache": ["cache", "info"],
        "live": ["live", "--scenario", "survey", "--duration", "0.4", "--log",
                 str(tmp / "run.csv")],
        "bench": ["bench", "--frames", "5", "--json", str(tmp / "bench.json")],
        "identify": ["identify", "--log", str(flight), "--out", str(tmp / "model.yaml")],
    }


def test_every_command_stops_quietly_on_a_closed_pipe(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    running = {}
    for name, args in commands(tmp_path).items():  # all at once: each mostly imports
        read, write = os.pipe()
        os.close(read)
        running[name] = subprocess.Popen([sys.executable, "-m", "rovlib", *args], stdout=write,
                                         stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        os.close(write)
    for name, process in running.items():
        _, error = process.communicate(timeout=180)
        assert (process.returncode, error) == (PIPE_CLOSED, ""), name
    with open(tmp_path / "odo.csv") as file:
        assert len(list(csv.DictReader(file))) == 1  # two pairs: one interval
    with open(tmp_path / "run.csv") as file:
        assert len([row for row in file if not row.startswith("#")]) >= 2
    assert (tmp_path / "calib.yaml").stat().st_size > 0
    assert (tmp_path / "recording" / "truth.csv").is_file()
    assert (tmp_path / "bench.json").stat().st_size > 0
    assert vehicle_model.load(tmp_path / "model.yaml").surge.inertia > 0


def test_the_usage_on_a_closed_pipe_is_quiet_too():
    read, write = os.pipe()
    os.close(read)
    result = subprocess.run([sys.executable, "-m", "rovlib", "--help"], stdout=write,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=60,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    os.close(write)
    assert result.stderr == "" and result.returncode in (0, PIPE_CLOSED)
