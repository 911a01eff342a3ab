"""Generated malformed inputs (Hypothesis, derandomized and bounded, so the run is the same on
every machine and short) for each parser a user's file or value reaches: calibrations in every
format, truth.csv and imu.csv, run logs, image files, MAVLink connection strings, and the
command line's values. Each ends in a result or in one RovlibError line; through the command
line, in a non-zero exit and one line on standard error, never a traceback."""

import contextlib
import io
import string
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rovlib.calibration import formats as calibration_io
from rovlib.recordings import runlog
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.core.images import read_gray
from rovlib.live.mavlink import parse_vehicle
from rovlib.sim.recording import read_imu, read_truth

SEEDS = Path(__file__).parent / "data" / "real_rig"
FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

# What a careless hand puts where a value goes: numbers of every size and kind, and text.
NUMBERS = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0, -1, 1e-300, 1e300, 640, 480, 535.0, 99999999]))
SCALARS = st.one_of(NUMBERS, st.text(max_size=8), st.booleans(), st.none())
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=17), max_leaves=20)
TOKENS = st.one_of(NUMBERS.map(str), st.text(string.printable, max_size=12),
                   st.sampled_from(["nan", "inf", "-inf", "1e309", "0", "-0.2", "0.2:0.6",
                                    "640x480", "0x0", "1,2,3", "", " ", "-"]))


def one_line_or_result(load):
    """``load()``'s result, or None after a RovlibError of one line; anything else fails."""
    try:
        return load()
    except RovlibError as error:
        assert "\n" not in str(error), str(error)
        return None


def spoiled(text: str, data) -> bytes:
    """``text`` with a few generated edits: bytes deleted, replaced or inserted anywhere."""
    raw = bytearray(text.encode())
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(raw)))
        what = data.draw(st.sampled_from(["delete", "replace", "insert"]))
        chunk = data.draw(st.binary(min_size=1, max_size=6) | st.sampled_from(
            [b"\n", b":", b"[", b"]", b"-", b"nan", b"1e999", b'"', b"  ", b"\t"]))
        end = min(len(raw), at + data.draw(st.integers(1, 40)))
        if what == "delete":
            del raw[at:end]
        elif what == "replace":
            raw[at:end] = chunk
        else:
            raw[at:at] = chunk
    return bytes(raw)


@FUZZ
@given(st.data())
def test_spoiled_calibrations_in_every_format(tmp_path_factory, data):
    name = data.draw(st.sampled_from(["rovlib.yaml", "minimal.yaml", "camchain.yaml",
                                      "ros/left.yaml", "ros/right.yaml"]))
    folder = tmp_path_factory.mktemp("spoiled")
    if name.startswith("ros/"):
        for side in ("left.yaml", "right.yaml"):
            (folder / side).write_bytes((SEEDS / "ros" / side).read_bytes())
        (folder / Path(name).name).write_bytes(spoiled((SEEDS / name).read_text(), data))
        target = folder
    else:
        target = folder / name
        target.write_bytes(spoiled((SEEDS / name).read_text(), data))
    calibration = one_line_or_result(lambda: calibration_io.load(target))
    if calibration is not None:  # read: then it is a rig the bounds allow
        assert 1 <= min(calibration.image_size) and max(calibration.image_size) <= 16384
        assert 1e-3 <= calibration.baseline <= 10
        assert np.isfinite(calibration.Q).all()


def _camera(data):
    """A Kalibr camera whose every field may be missing or of any value."""
    fields = {"camera_model": st.sampled_from(["pinhole", "omni", 3]) | SCALARS,
              "distortion_model": st.sampled_from(["radtan", "equidistant", "fov"]) | SCALARS,
              "intrinsics": st.lists(NUMBERS, min_size=4, max_size=4) | VALUES,
              "distortion_coeffs": st.lists(NUMBERS, min_size=4, max_size=4) | VALUES,
              "resolution": st.sampled_from([[640, 480], [99999999, 480]]) | VALUES,
              "T_cn_cnm1": st.just(np.eye(4).tolist()) | VALUES}
    return {key: data.draw(value) for key, value in fields.items()
            if data.draw(st.booleans())}


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_generated_kalibr_ros_and_opencv_files(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("generated")
    kind = data.draw(st.sampled_from(["kalibr", "ros", "opencv"]))
    if kind == "kalibr":
        target = folder / "camchain.yaml"
        target.write_text(yaml.safe_dump({"cam0": _camera(data), "cam1": _camera(data)}))
    elif kind == "ros":
        target = folder
        for side in ("left.yaml", "right.yaml"):
            info = yaml.safe_load((SEEDS / "ros" / side).read_text())
            key = data.draw(st.sampled_from(sorted(info)))
            info[key] = data.draw(VALUES | st.fixed_dictionaries(
                {"rows": SCALARS, "cols": SCALARS, "data": VALUES}))
            (folder / side).write_text(yaml.safe_dump(info))
    else:
        target = folder / "calib.yaml"
        blocks = []
        for key in data.draw(st.lists(st.sampled_from(
                ["K1", "D1", "K2", "D2", "R", "T", "Q", "P1", "image_size", "model"]),
                max_size=8)):
            rows, cols = data.draw(TOKENS), data.draw(TOKENS)
            items = data.draw(st.lists(TOKENS.filter(lambda t: not set(t) & set("[],\n")),
                                       max_size=20))
            blocks.append(f"{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n"
                          f"   dt: {data.draw(st.sampled_from(['d', 'f', 'x', '3d', '']))}\n"
                          f"   data: [ {', '.join(items)} ]\n")
        target.write_text("%YAML:1.0\nimage_width: 640\nimage_height: 480\n" +
                          "".join(blocks))
    one_line_or_result(lambda: calibration_io.load(target))


CSV_TEXT = st.lists(st.lists(st.one_of(TOKENS, st.just("1.5")), max_size=9).map(",".join),
                    max_size=6).map("\n".join)


@FUZZ
@given(header=st.sampled_from(["t,u,v,w\n", "t,gx,gy,gz,ax,ay,az\n", ""]), body=CSV_TEXT)
def test_generated_truth_and_imu_files(tmp_path_factory, header, body):
    path = tmp_path_factory.mktemp("csv") / "file.csv"
    path.write_text(header + body)
    one_line_or_result(lambda: read_truth(path))
    one_line_or_result(lambda: read_imu(path))


@FUZZ
@given(text=st.text(max_size=300), magic=st.booleans(), raw=st.binary(max_size=200))
def test_generated_run_logs_and_image_files(tmp_path_factory, text, magic, raw):
    folder = tmp_path_factory.mktemp("files")
    log = folder / "run.csv"
    log.write_text((runlog.MAGIC + text) if magic else text)
    one_line_or_result(lambda: runlog.read_log(log))
    for suffix in (".png", ".jpg"):
        image = folder / f"frame{suffix}"
        image.write_bytes(raw)
        one_line_or_result(lambda: read_gray(image))
    truncated = folder / "real.png"  # a real image cut anywhere
    real = (SEEDS.parents[2] / "data" / "opencv_stereo_chessboard" / "left01.jpg").read_bytes()
    truncated.write_bytes(real[:len(raw) * 100])
    one_line_or_result(lambda: read_gray(truncated))


@FUZZ
@given(spec=st.one_of(st.text(max_size=40), TOKENS.map(lambda t: f"mavlink:udpin:{t}"),
                      TOKENS.map(lambda t: f"mavlink:udpin:127.0.0.1:14550?system={t}")))
def test_generated_vehicle_connection_strings(spec):
    one_line_or_result(lambda: parse_vehicle(spec))


def run_cli(argv) -> tuple[int, str]:
    """``rovlib ARGV`` in this process: its exit status and standard error."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exit:  # argparse's own refusals
            code = exit.code
    return code, err.getvalue()


def no_traceback(code, err):
    assert "Traceback" not in err
    if code != 0:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and ": error: " in lines[0], err


GEOMETRY = ["--distance", "--speed", "--rate", "--tilts", "--required", "--focal-mm",
            "--pixel-um", "--size"]


@pytest.mark.slow
@FUZZ
@given(st.data())
def test_the_command_line_with_generated_values(tmp_path_factory, data):
    """geometry with any of its values generated; odometry with a generated calibration (it
    stops at the calibration or at the missing frames, before any work); live and simulate with
    generated setpoint changes, sensor faults and a scenario name (they stop before flying:
    the log or the output folder is refused last)."""
    folder = tmp_path_factory.mktemp("cli")
    args = {"--distance": "0.2:0.6", "--speed": "0.2"}
    for option in data.draw(st.lists(st.sampled_from(GEOMETRY), min_size=1, max_size=3)):
        args[option] = data.draw(TOKENS)
    argv = ["geometry"] + [item for pair in args.items() for item in pair]
    code, err = run_cli(argv)
    no_traceback(code, err)
    calib = folder / "calib.yaml"
    calib.write_bytes(spoiled((SEEDS / "rovlib.yaml").read_text(), data))
    code, err = run_cli(["odometry", "--left", str(folder / "none*.png"), "--right",
                         str(folder / "none*.png"), "--calib", str(calib), "--out",
                         str(folder / "out.csv")])
    assert code == 2 and not (folder / "out.csv").exists()
    no_traceback(code, err)
    (folder / "taken.csv").write_text("")
    live = ["live", "--scenario", data.draw(st.sampled_from(["survey", "nowhere"]) | TOKENS),
            "--log", str(folder / "taken.csv")]
    for option in data.draw(st.lists(st.sampled_from(["--set", "--nan-sensor", "--rate",
                                                       "--drop", "--condition"]), max_size=2)):
        live += [option, data.draw(TOKENS)]
    code, err = run_cli(live)
    assert code != 0
    no_traceback(code, err)
