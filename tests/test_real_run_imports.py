"""A run on a real vehicle loads no simulator module (docs/design.md § The vehicle's model).

``rovlib live --vehicle mavlink:... --recording L R --calib rig.yaml`` is run as a user runs it, in
a fresh interpreter, against an ArduSub-like endpoint on the loopback interface
(``rovlib.sim.ardusub``, in this test's process: the vehicle's side, not the user's), and the
interpreter then lists every ``rovlib.sim`` module it has loaded: none may be. The same for the dry
run on a recording without a vehicle. The recording is a short one written by the simulator with
its calibration and ``truth.csv``, as a user's own folder could be (a truth file is read by the
recording's reader, ``rovlib.recordings.sequences``, not by the simulator). Every wait is bounded; the stub and
the subprocess end in the test.
"""

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rovlib.control import missions, vehicle_model
from rovlib.recordings import runlog
from rovlib.sim import recording
from rovlib.sim.vehicle import PARAMETER_SETS, plant_model
from rovlib.sim.ardusub import ArduSubStub

pytestmark = pytest.mark.slow  # each test here takes over 3 s under make test

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 180  # the subprocess: importing numpy, OpenCV and pymavlink, then a 1 s run

# runs rovlib's command-line entry point, then prints its exit status and the loaded modules
PROBE = ("import json, sys\n"
         "from rovlib.cli import main\n"
         "code = main(sys.argv[1:])\n"
         "print(json.dumps({'code': code, 'sim': sorted(m for m in sys.modules\n"
         "    if m == 'rovlib.sim' or m.startswith('rovlib.sim.'))}))\n")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return recording.simulate(missions.scenario("constant-heading", 0.2),
                              tmp_path_factory.mktemp("real") / "rec", 1.0, progress=False)


def run_live(arguments: list[str]) -> tuple[dict, subprocess.CompletedProcess]:
    """``rovlib live ARGUMENTS`` in a fresh interpreter: (its report, the process)."""
    result = subprocess.run([sys.executable, "-c", PROBE, "live", *arguments],
                            capture_output=True, text=True, cwd=ROOT, timeout=TIMEOUT_S,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "TQDM_DISABLE": "1"})
    lines = result.stdout.strip().splitlines()
    assert lines, f"no output; stderr: {result.stderr[-2000:]}"
    return json.loads(lines[-1]), result


def test_a_real_vehicle_run_loads_no_simulator_module(folder, tmp_path):
    port = free_port()
    source = ["--recording", str(folder / "left"), str(folder / "right"),
              "--calib", str(folder / "calib.yaml")]
    log = tmp_path / "run.csv"
    with ArduSubStub(port, rates_hz={"HEARTBEAT": 5.0}, heading_deg=123.0):
        report, result = run_live(["--vehicle", f"mavlink:udpin:127.0.0.1:{port}", *source,
                                   "--scenario", "constant-heading", "--duration", "1",
                                   "--log", str(log)])
    assert report["code"] == 0, result.stderr[-2000:]
    assert report["sim"] == [], f"a real-vehicle run loaded {report['sim']}"
    # it did run: each of the 6 ticks of 1 s at 0.2 s was flown or, on a machine too loaded to keep
    # the wall clock, counted as missed (a real-time loop skips a late tick, never queues it)
    loops = len(runlog.read_log(log))
    missed = re.search(r"missed ticks (\d+)", result.stdout)
    assert loops >= 1 and missed and loops + int(missed.group(1)) == 6, result.stdout[-2000:]
    # and the dry run on the recording alone (no vehicle: nothing reads a compass), the rovlib
    # preset flying on the user's model file
    dry = tmp_path / "dry.csv"
    model = vehicle_model.save(plant_model(PARAMETER_SETS["bluerov2"]), tmp_path / "rov.yaml")
    report, result = run_live([*source, "--scenario", "constant-heading", "--duration", "1",
                               "--log", str(dry), "--imu", str(write_imu_file(tmp_path)),
                               "--controller", "rovlib", "--model", str(model)])
    assert report["code"] == 0, result.stderr[-2000:]
    assert report["sim"] == [], f"a dry run on a recording loaded {report['sim']}"
    record = runlog.read_log(dry)
    assert record.metadata["heading_reference"] == "arming"
    assert record.metadata["heading_at_arming_deg"] is None  # a recording has no compass
    assert "no compass reading at arming" in result.stdout


def test_the_simulator_still_loads_it_for_a_simulated_run(tmp_path):
    # the control: the probe does see the simulator when the command flies it
    report, result = run_live(["--scenario", "constant-heading", "--duration", "0.4",
                               "--log", str(tmp_path / "sim.csv")])
    assert report["code"] == 0, result.stderr[-2000:]
    assert "rovlib.sim.simulated_vehicle" in report["sim"]


def write_imu_file(folder: Path) -> Path:
    path = folder / "imu.yaml"
    path.write_text("accelerometer_noise_density: 1.0e-3\naccelerometer_random_walk: 3.0e-3\n"
                    "gyroscope_noise_density: 7.0e-5\ngyroscope_random_walk: 2.0e-5\n"
                    "update_rate: 100.0\n")
    return path
