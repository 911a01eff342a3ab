"""Ctrl-C and SIGTERM in the middle of a run (``rovlib.cli``): one line, the shell's status for
the signal (130, 143), no traceback, and the run log whole up to its last loop; on a vehicle
that rovlib was commanding, neutral sticks and a disarm before it exits. Real processes,
loopback only, every wait bounded, every process ended by the test."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rovlib.recordings import runlog
from rovlib.cli import INTERRUPTED, TERMINATED
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.ardusub import ArduSubStub
from test_mavlink import free_port, wait_for

pytestmark = pytest.mark.slow  # each test here takes over 3 s under make test

ROOT = Path(__file__).resolve().parents[1]


def _as_a_terminal_does():
    """In the child before it runs: SIGINT and SIGTERM at their defaults and unblocked, as in a
    shell's foreground job, whatever the test process's own threads and libraries set."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def start(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "rovlib", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            cwd=cwd, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=_as_a_terminal_does)


def rows(path: Path) -> int:
    return path.read_text().count("\n") - 2 if path.is_file() else 0


def stop(process, signum, log: Path, loops: int = 3):
    """Send ``signum`` once ``log`` holds ``loops`` loops; (status, stderr)."""
    try:
        assert wait_for(lambda: rows(log) >= loops or process.poll() is not None, 60, 0.05)
        assert process.poll() is None, process.communicate()
        process.send_signal(signum)
        _, err = process.communicate(timeout=30)
        return process.returncode, err
    finally:
        process.kill()
        process.wait(10)


def test_a_signal_mid_run_ends_it_in_one_line_with_the_log_whole(tmp_path):
    runs = {}
    for signum in (signal.SIGINT, signal.SIGTERM):  # side by side: each mostly imports
        log = tmp_path / f"{signum.name}.csv"
        runs[signum] = start(["live", "--scenario", "survey", "--duration", "60", "--log",
                              str(log)], tmp_path), log
    for signum, status, word in ((signal.SIGINT, INTERRUPTED, "interrupted"),
                                 (signal.SIGTERM, TERMINATED, "terminated")):
        process, log = runs[signum]
        code, err = stop(process, signum, log)
        assert (code, err) == (status, f"rovlib: {word}\n")
        record = runlog.read_log(log)
        assert not record.truncated and len(record) >= 3  # every loop begun was finished


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    return recording.simulate(missions.scenario("constant-surge", 0.2),
                              tmp_path_factory.mktemp("signals") / "rec", 1.0)


def test_sigterm_on_an_armed_vehicle_disarms_it_before_exiting(rendered, tmp_path):
    port = free_port()
    with ArduSubStub(port, rates_hz={"HEARTBEAT": 5.0}) as stub:
        log = tmp_path / "live.csv"
        process = start(["live", "--scenario", "constant-surge", "--duration", "60", "--log",
                         str(log), "--recording", str(rendered / "left"),
                         str(rendered / "right"), "--calib", str(rendered / "calib.yaml"),
                         "--vehicle", f"mavlink:udpin:127.0.0.1:{port}", "--arm"], tmp_path)
        code, err = stop(process, signal.SIGTERM, log, loops=2)
        assert code == TERMINATED and err.splitlines()[-1] == "rovlib: terminated"
        assert "Traceback" not in err
        assert wait_for(lambda: not stub.armed, 3.0)
        assert [text for _, text in stub.events] == ["armed", "disarmed"]  # asked, no failsafe
        assert stub.manual_controls()[-1].fields["z"] == 500  # neutral sticks first
    assert not runlog.read_log(log).truncated
