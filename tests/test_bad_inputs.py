"""Images, recordings, their truth and IMU files, run logs, result-cache entries and environment
variables as a careless user or a torn copy leaves them: each gives a result (with a line
saying what was skipped) or one line naming the file and what is wrong, a non-zero exit and no
output file. Hand-written cases, one a failure; the generated ones are in test_fuzz_inputs."""

import dataclasses
import shutil
import warnings

import numpy as np
import pytest
from PIL import Image

from rovlib.recordings import runlog
from rovlib.studies import cache
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.core.images import numbering_gap, read_color, read_gray
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.recording import read_imu, read_truth


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Five rendered stereo pairs (0000..0004), their calib.yaml and truth.csv."""
    return recording.simulate(missions.scenario("survey", 0.15),
                              tmp_path_factory.mktemp("bad-inputs") / "rec", 0.8)


@pytest.fixture
def copy(rendered, tmp_path):
    folder = tmp_path / "rec"
    shutil.copytree(rendered, folder)
    return folder


def odometry(folder, capsys):
    out = folder / "estimates.csv"
    code = main(["odometry", "--left", str(folder / "left" / "*.png"), "--right",
                 str(folder / "right" / "*.png"), "--calib", str(folder / "calib.yaml"),
                 "--out", str(out)])
    captured = capsys.readouterr()
    return code, captured.err, out


def refused(code, err, out, *names):
    assert code == 2 and not out.exists()
    assert err.count("\n") == 1 and err.startswith("rovlib: error: ")
    for name in names:
        assert str(name) in err, (name, err)
    return True


def test_a_16_bit_image_is_scaled_not_clipped_and_a_float_one_refused(rendered, tmp_path):
    eight = read_gray(rendered / "left" / "0001.png")
    sixteen = tmp_path / "sixteen.png"
    Image.fromarray(eight.astype(np.uint16) * 257).save(sixteen)
    assert Image.open(sixteen).mode == "I;16"
    assert np.array_equal(read_gray(sixteen), eight)  # Pillow's own convert gives all 255
    assert np.array_equal(read_color(sixteen)[..., 1], eight)
    floating = tmp_path / "float.tiff"
    Image.fromarray(eight.astype(np.float32)).save(floating)
    with pytest.raises(RovlibError, match="float.tiff: it is floating-point grey"):
        read_gray(floating)


def test_a_recording_of_another_size_is_refused_before_the_run(copy, capsys):
    for path in (copy / "right").glob("*.png"):
        Image.open(path).resize((384, 288)).save(path)
    assert refused(*odometry(copy, capsys), copy / "right" / "0000.png", "384x288", "768x576")
    log = copy / "live.csv"
    assert main(["live", "--scenario", "survey", "--log", str(log), "--recording",
                 str(copy / "left"), str(copy / "right"), "--calib",
                 str(copy / "calib.yaml")]) == 2
    assert "384x288" in capsys.readouterr().err and not log.exists()


def test_unreadable_frames_mid_recording_are_skipped_and_named(copy, capsys):
    (copy / "left" / "0002.png").write_bytes((copy / "left" / "0002.png").read_bytes()[:900])
    (copy / "right" / "0003.png").write_text("not an image")
    image = Image.open(copy / "left" / "0001.png").convert("RGB")  # colour beside grey: read
    image.save(copy / "left" / "0001.png")
    code, err, out = odometry(copy, capsys)
    assert code == 0 and out.is_file()
    lines = err.splitlines()
    assert len(lines) == 2 and "0002.png: image file is truncated" in lines[0]
    assert "0003.png" in lines[1] and "Traceback" not in err


def test_left_and_right_numbered_differently_are_refused_and_a_gap_is_said(copy, capsys):
    (copy / "left" / "0004.png").rename(copy / "left" / "0005.png")
    assert refused(*odometry(copy, capsys), "0005.png", "0004.png", "missing on one side")
    (copy / "right" / "0004.png").rename(copy / "right" / "0005.png")
    code, err, out = odometry(copy, capsys)
    assert code == 0 and out.is_file()
    assert err.strip() == ("warning: frame numbers jump from 0003.png to 0005.png (1 such jumps; "
                           "the usual step is 1): a frame missing? each interval is taken as "
                           "one frame period")
    assert numbering_gap(["a/left01.jpg", "a/left02.jpg", "a/left03.jpg"]) == ""
    assert numbering_gap(["a.png", "b.png", "c.png"]) == ""  # not numbered: nothing to say


@pytest.mark.parametrize("spoil, message", [
    (lambda text: text[:-25], "line 5: .* values for 18 columns"),  # a torn last line
    (lambda text: text.replace("0.", "x.", 1), "line 2: could not convert"),
    (lambda text: text.splitlines()[0] + "\n", "has no rows"),
    (lambda text: "t,t\n1,2\n", "repeated column names"),
    (lambda text: "", "has no rows"),
])
def test_a_malformed_truth_file_is_one_line_naming_it(copy, capsys, spoil, message):
    truth = copy / "truth.csv"
    truth.write_text(spoil(truth.read_text()))
    with pytest.raises(RovlibError, match=message):
        read_truth(truth)
    log = copy / "live.csv"
    assert main(["live", "--scenario", "survey", "--log", str(log), "--recording",
                 str(copy / "left"), str(copy / "right"), "--calib",
                 str(copy / "calib.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(truth) in err and not log.exists()


def test_a_torn_imu_file_names_its_line(tmp_path):
    imu = tmp_path / "imu.csv"
    imu.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,-9.8\n0.01,0,0,0,0,")
    with pytest.raises(RovlibError, match="imu.csv line 3: 6 values for 7 columns"):
        read_imu(imu)
    imu.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,zero,0,0,-9.8\n")
    with pytest.raises(RovlibError, match="imu.csv line 2: could not convert"):
        read_imu(imu)


def test_a_run_log_torn_or_of_another_kind(rendered, tmp_path):
    log = tmp_path / "run.csv"
    with runlog.RunLog(log, ("t", "surge")) as writer:
        for k in range(3):
            writer.write({"t": 0.2 * k, "surge": 0.1})
    log.write_text(log.read_text()[:-3])  # killed mid-row
    record = runlog.read_log(log)
    assert record.truncated and len(record) == 2
    with pytest.raises(RovlibError, match="truth.csv is not a rovlib run log"):
        runlog.read_log(rendered / "truth.csv")  # a foreign header
    log.write_text(log.read_text().replace("t,surge", "t,surge,heave"))
    with pytest.raises(RovlibError, match="run.csv line 3: 2 values for 3 columns"):
        runlog.read_log(log)


def test_a_corrupt_cache_entry_is_computed_again_with_a_warning():
    calls = []

    def compute():
        calls.append(1)
        return {"answer": 42}

    assert cache.remember({"what": "bad-inputs"}, compute) == {"answer": 42}
    (entry,) = cache.entries(kinds=(cache.RESULTS,))
    entry.write_bytes(entry.read_bytes()[:40])  # torn
    with pytest.warns(cache.CorruptEntryWarning, match=f"{entry.name} cannot be read"):
        assert cache.remember({"what": "bad-inputs"}, compute) == {"answer": 42}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rewritten whole: read back without a word
        assert cache.remember({"what": "bad-inputs"}, compute) == {"answer": 42}
    assert len(calls) == 2


def test_environment_variables_that_cannot_be_are_one_line(tmp_path, monkeypatch, capsys):
    not_a_folder = tmp_path / "cache-file"
    not_a_folder.write_text("")
    monkeypatch.setenv("ROVLIB_CACHE", str(not_a_folder))
    assert main(["cache", "info"]) == 2
    assert main(["experiment", "--table", "2", "--out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all("ROVLIB_CACHE" in line and "not a folder" in line
                                 for line in err)
    assert not (tmp_path / "t.csv").exists()


def test_a_foreign_csv_given_as_the_flights_file_is_not_written_into(rendered, tmp_path,
                                                                     capsys):
    foreign = tmp_path / "truth.csv"
    shutil.copy(rendered / "truth.csv", foreign)
    before = foreign.read_bytes()
    assert main(["experiment", "--table", "2", "--duration", "0.2", "--out",
                 str(tmp_path / "t.csv"), "--flights", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{foreign} is not a flights file" in err
    assert foreign.read_bytes() == before and not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("args, message", [
    (["simulate", "--scenario", "survey", "--rate", "nan"], "rate must be finite"),
    (["simulate", "--scenario", "survey", "--seed", "-1"], "a seed is a whole number from 0"),
    (["live", "--scenario", "survey", "--seed", "-3"], "a seed is a whole number from 0"),
    (["odometry", "--tilt-deg", "nan"], "--tilt-deg must be finite"),
])
def test_command_line_values_that_raised_deep_inside_are_one_line(rendered, tmp_path, capsys,
                                                                  args, message):
    where = {"simulate": ["--duration", "0.4", "--out", str(tmp_path / "new")],
             "live": ["--duration", "0.4", "--log", str(tmp_path / "run.csv")],
             "odometry": ["--left", str(rendered / "left" / "*.png"), "--right",
                          str(rendered / "right" / "*.png"), "--calib",
                          str(rendered / "calib.yaml"), "--out", str(tmp_path / "o.csv")]}
    try:
        code = main(args + where[args[0]])
    except SystemExit as exit:  # argparse's refusals
        code = exit.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_an_unreadable_first_frame_is_skipped_not_fatal(copy, capsys):
    (copy / "left" / "0000.png").write_bytes(b"")
    code, err, out = odometry(copy, capsys)
    assert code == 0 and out.is_file() and "frame 0: cannot read image" in err


def test_a_long_lens_is_designed_for_not_crashed_on():
    """``rovlib geometry --focal-mm 1157`` raised scipy's "f(a) and f(b) must have different
    signs": its footprint, millimetres at unit distance, lost its digits in cv2's float32
    intersection. The largest baseline scales as 1 / f (the footprint does)."""
    from rovlib.calibration.geometry import critical_ratio, paper_camera

    short = paper_camera()
    long = dataclasses.replace(short, focal_length_m=1.157)
    ratio = critical_ratio(long, "across") / critical_ratio(short, "across")
    assert ratio == pytest.approx(short.focal_length_m / 1.157, rel=1e-6)
