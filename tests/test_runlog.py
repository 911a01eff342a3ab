"""Run log: rows survive a killed writer, NaN round trip, refusals, and the plotted lines."""

import math
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from rovlib.core.errors import RovlibError  # noqa: E402
from rovlib.live.loop import LOG_COLUMNS
from rovlib.live.scoring import iae  # noqa: E402
from rovlib.recordings.runlog import RunLog, plot_log, plot_run, read_log  # noqa: E402

COLUMNS = ("t", "value", "mode")


def test_write_and_read_back_with_nan_and_text(tmp_path):
    path = tmp_path / "run.csv"
    with RunLog(path, COLUMNS, {"scenario": "combined", "seed": 3}) as log:
        log.write({"t": 0.0, "value": 1.5, "mode": "auto"})
        log.write({"t": 0.2, "value": math.nan, "mode": "hold, last"})
        log.write({"t": np.float64(0.4), "value": math.inf, "mode": "auto"})
        log.write({"t": 0.6, "value": True, "mode": "auto"})
    record = read_log(path)
    assert record.metadata == {"scenario": "combined", "seed": 3} and not record.truncated
    assert len(record) == 4
    np.testing.assert_array_equal(record["t"], [0.0, 0.2, 0.4, 0.6])
    assert record["value"][0] == 1.5 and math.isnan(record["value"][1])
    assert math.isnan(record["value"][2]) and record["value"][3] == 1.0  # inf is written nan
    assert list(record["mode"]) == ["auto", "hold, last", "auto", "auto"]
    assert path.read_text().splitlines()[0].startswith('# rovlib run log v1 {"scenario"')


def test_bad_rows_existing_files_and_missing_folders_are_refused(tmp_path):
    path = tmp_path / "run.csv"
    with RunLog(path, COLUMNS, {}) as log:
        with pytest.raises(RovlibError, match=r"unknown columns \['speed'\] and lacks \['mode'\]"):
            log.write({"t": 0, "value": 1, "speed": 2})
        with pytest.raises(RovlibError, match="column value must be a number or text"):
            log.write({"t": 0, "value": [1], "mode": "x"})
        with pytest.raises(RovlibError, match="column mode text must be one line"):
            log.write({"t": 0, "value": 1, "mode": "two\nlines"})
        log.write({"t": 0, "value": 1, "mode": "x"})
    before = path.read_bytes()
    with pytest.raises(RovlibError, match="already exists"):
        RunLog(path, COLUMNS, {})
    assert path.read_bytes() == before
    with RunLog(path, COLUMNS, {"again": True}, overwrite=True) as log:
        log.write({"t": 1, "value": 2, "mode": "y"})
    assert read_log(path).metadata == {"again": True} and len(read_log(path)) == 1
    with pytest.raises(RovlibError, match="folder .*nowhere for the run log does not exist"):
        RunLog(tmp_path / "nowhere" / "run.csv", COLUMNS, {})


KILLED_WRITER = """
import os, signal, sys
from rovlib.recordings.runlog import RunLog
log = RunLog(sys.argv[1], ("t", "value"), {"killed": True})
for k in range(int(sys.argv[2])):
    log.write({"t": 0.2 * k, "value": k * k})
log._file.write("9.9,12")  # half of the next row, flushed, then the process dies
log._file.flush()
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_writer_loses_only_the_row_in_flight(tmp_path):
    path = tmp_path / "killed.csv"
    done = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path), "25"], timeout=60,
                          cwd=Path(__file__).resolve().parents[1])  # this checkout's rovlib
    assert done.returncode == -9
    record = read_log(path)
    assert record.truncated and record.metadata == {"killed": True}
    np.testing.assert_allclose(record["t"], 0.2 * np.arange(25))
    np.testing.assert_array_equal(record["value"], np.arange(25) ** 2)


def test_not_a_run_log_and_empty_ones_are_named(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    other = tmp_path / "other.csv"
    other.write_text("t,value\n0,1\n")
    header_only = tmp_path / "header.csv"
    with RunLog(header_only, COLUMNS, {}):
        pass
    for path, message in ((empty, "empty.csv is empty"), (other, "other.csv is not a rovlib run"),
                          (header_only, "header.csv has no complete rows"),
                          (tmp_path / "absent.csv", "cannot read run log .*absent.csv")):
        with pytest.raises(RovlibError, match=message):
            read_log(path)
    broken = tmp_path / "broken.csv"
    broken.write_text('# rovlib run log v1 {}\nt,value\n0,1\n0.2\n0.4,3\n')
    with pytest.raises(RovlibError, match="broken.csv line 4: 1 values for 2 columns"):
        read_log(broken)


def synthetic_record(tmp_path):
    """A loop-shaped log: heading ramps through 360 (true and compass wrapped), surge and
    distance with a setpoint step, raw = true + 0.01, filtered = true, one vision gap."""
    t = np.arange(0, 20.0, 0.2)
    n = len(t)
    heading = (300 + 6 * t) % 360  # crosses 360 at t = 10 s
    values = {c: np.zeros(n) for c in LOG_COLUMNS}
    values.update(t=t, heading_setpoint_deg=np.where(t < 10, 300.0, 20.0), heading_deg=heading,
                  compass_deg=(heading + 1.0) % 360, surge_setpoint_m_s=np.where(t < 5, 0, 0.2),
                  surge_m_s=0.01 * t, surge_raw_m_s=0.01 * t + 0.01, surge_filtered_m_s=0.01 * t,
                  distance_setpoint_m=np.full(n, 0.4), distance_m=0.4 + 0.001 * t,
                  distance_raw_m=0.41 + 0.001 * t, distance_filtered_m=0.4 + 0.001 * t)
    values["distance_raw_m"][7] = math.nan
    path = tmp_path / "loop.csv"
    with RunLog(path, LOG_COLUMNS, {"scenario": "synthetic"}) as log:
        for k in range(n):
            log.write({c: values[c][k] for c in LOG_COLUMNS})
    return read_log(path), values


def lines_by_label(ax):
    return {line.get_label(): np.asarray(line.get_ydata(), float) for line in ax.get_lines()}


def test_plot_log_draws_setpoint_true_raw_filtered_and_unwraps_heading(tmp_path):
    record, values = synthetic_record(tmp_path)
    assert iae(record, "distance") == pytest.approx(np.sum(0.001 * values["t"][:-1] * 0.2))
    ax = plot_log(record, "heading")
    lines = lines_by_label(ax)
    assert set(lines) == {"setpoint", "true", "compass"}
    np.testing.assert_allclose(lines["true"], 300 + 6 * values["t"], atol=1e-6)  # no 360 jump
    np.testing.assert_allclose(lines["compass"], 301 + 6 * values["t"], atol=1e-6)
    np.testing.assert_allclose(lines["setpoint"], np.where(values["t"] < 10, 300, 380))
    ax = plot_log(record, "surge")
    lines = lines_by_label(ax)
    assert set(lines) == {"setpoint", "true", "raw", "filtered"}
    np.testing.assert_allclose(lines["raw"], values["surge_raw_m_s"])
    np.testing.assert_allclose(lines["setpoint"], values["surge_setpoint_m_s"])
    lines = lines_by_label(plot_log(record, "distance"))
    assert math.isnan(lines["raw"][7]) and lines["filtered"][3] == pytest.approx(0.4006)
    fig = plot_run(record)
    assert len(fig.axes) == 3 and fig._suptitle.get_text() == "synthetic"
    plt.close("all")
    with pytest.raises(RovlibError, match="unknown quantity 'depth'"):
        plot_log(record, "depth")
    path = tmp_path / "bare.csv"
    with RunLog(path, ("t", "value"), {}) as log:
        log.write({"t": 0, "value": 1})
    with pytest.raises(RovlibError, match="lacks the columns for surge: t, surge_setpoint_m_s"):
        plot_log(read_log(path), "surge")
