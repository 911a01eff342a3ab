"""ROS bags in (``rovlib.recordings.bags``, ``rovlib odometry --bag``): a rendered flight written by the test
as a ROS 1 bag and as ROS 2 bags (sqlite3 and mcap) gives the same odometry as its folder, to the
last digit, with the rig read from the camera_info topics; a gap in the stamps is measured over
its real duration; unpaired frames are skipped and counted; and a wrong topic, stamps that go
back, or a bag without camera_info are refused in one line."""

import csv

import cv2
import numpy as np
import pytest

from rovlib.estimation import odometry
from rovlib.recordings import bags
from rovlib.vision import pipeline
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import recording

pytest.importorskip("rosbags")

FRAMES = 8
LEFT, RIGHT = "/stereo/left/image_raw", "/stereo/right/image_raw"


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """Eight rendered frames of the survey at 5 frames/s (0.2 s apart, exact in ns), as a
    recording folder, and their stamps."""
    camera = recording.build_camera()
    frames = recording.fly_window(missions.scenario("survey", 0.15), 29.6, FRAMES,
                                  camera=camera)
    out = tmp_path_factory.mktemp("flight")
    for side in ("left", "right"):
        (out / side).mkdir()
    for k, frame in enumerate(frames):
        for side, image in zip(("left", "right"), frame.images):
            assert cv2.imwrite(str(out / side / f"{k:04d}.png"), image)
    camera.calibration.save(out / "calib.yaml")
    recording.write_truth(recording.truth_rows(frames), out / "truth.csv")
    stamps = np.array([round(f.t * 1e9) for f in frames], np.int64)
    return {"folder": out, "frames": frames, "stamps": stamps, "calibration": camera.calibration,
            "pairs": [f.images for f in frames]}


def read_rows(path):
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def folder_rows(flight, tmp_path):
    out = tmp_path / "folder.csv"
    folder = flight["folder"]
    assert main(["odometry", "--left", str(folder / "left/*.png"), "--right",
                 str(folder / "right/*.png"), "--calib", str(folder / "calib.yaml"),
                 "--out", str(out)]) == 0
    return read_rows(out)


@pytest.mark.slow
@pytest.mark.parametrize("storage, encoding", [("ros1", "mono8"), ("sqlite3", "rgb8"),
                                               ("mcap", "png")])
def test_a_bag_gives_the_folders_odometry_to_the_last_digit(flight, tmp_path, capsys, storage,
                                                            encoding):
    bag = bags.write(tmp_path / ("run.bag" if storage == "ros1" else "run"), flight["pairs"],
                     flight["stamps"], flight["calibration"], (LEFT, RIGHT), encoding, storage)
    expected = folder_rows(flight, tmp_path)
    out = tmp_path / "bag.csv"
    assert main(["odometry", "--bag", str(bag), "--left-topic", LEFT, "--right-topic", RIGHT,
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "camera_info" in printed and "0 frames without a partner" in printed
    got = read_rows(out)
    assert len(got) == len(expected) == FRAMES - 1
    drop = {"loop_ms"}  # a timing
    assert [{k: v for k, v in r.items() if k not in drop} for r in got] == \
        [{k: v for k, v in r.items() if k not in drop} for r in expected]
    assert sum(r["valid"] == "1" for r in got) >= FRAMES - 2  # the rows compared say something


def test_the_rig_from_camera_info_is_the_calibration_it_was_written_from(flight, tmp_path):
    bag = bags.write(tmp_path / "run.bag", flight["pairs"][:2], flight["stamps"][:2],
                     flight["calibration"])
    read = bags.read(bag, LEFT, RIGHT).calibration
    original = flight["calibration"]
    for name in ("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2"):
        np.testing.assert_array_equal(getattr(read, name), getattr(original, name), name)
    np.testing.assert_allclose(read.R, original.R, atol=1e-12)
    np.testing.assert_allclose(read.T, original.T, atol=1e-12)


def test_a_gap_in_the_stamps_is_measured_over_its_real_duration(flight):
    """Frame 3 lost: the interval 2 -> 4 lasts 0.4 s and moves the camera twice as far; the
    velocity over it must be the truth's (mean of intervals 2 and 3), not twice it."""
    keep = [k for k in range(FRAMES) if k != 3]
    pairs = [flight["pairs"][k] for k in keep]
    rows = odometry.run(pairs, flight["calibration"], 5.0, pipeline.FAST,
                        stamps_ns=flight["stamps"][keep])
    gap = rows[2]
    assert gap["dt"] == pytest.approx(0.4) and gap["t"] == pytest.approx(0.4)
    assert rows[3]["t"] == pytest.approx(0.8) and rows[3]["dt"] == pytest.approx(0.2)
    truth = recording.read_truth(flight["folder"] / "truth.csv")
    true_v = (truth["v"][2] + truth["v"][3]) / 2
    assert gap["valid"]
    assert abs(gap["v"] - true_v) < 0.05 * abs(true_v), (gap["v"], true_v)
    # and the filters predicted over 0.4 s: the same frames at a nominal 0.2 s differ
    nominal = odometry.run(pairs, flight["calibration"], 5.0, pipeline.FAST)
    assert abs(nominal[2]["v"] - 2 * true_v) < 0.1 * abs(true_v)


def write_messages(bag, messages):
    """A ROS 1 bag of mono8 images: (side, header stamp, recording time, image) in order."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(bag) as writer:
        connections = [writer.add_connection(t, bags.IMAGE, typestore=store)
                       for t in (LEFT, RIGHT)]
        for side, stamp, recorded, image in messages:
            message = bags._image_message(store.types, bags._header(store.types, int(stamp), True),
                                          image, "mono8")
            writer.write(connections[side], int(recorded),
                         store.serialize_ros1(message, bags.IMAGE))
    return bag


def test_frames_without_a_partner_are_skipped_and_counted(flight, tmp_path, capsys):
    """Frame 4's right view 50 ms late: neither view of frame 4 has a partner."""
    stamps = flight["stamps"]
    messages = [(side, stamp + (50_000_000 if (k, side) == (4, 1) else 0),
                 stamp + (50_000_000 if (k, side) == (4, 1) else 0), image)
                for k, (stamp, pair) in enumerate(zip(stamps, flight["pairs"]))
                for side, image in enumerate(pair)]
    bag = write_messages(tmp_path / "gappy.bag", messages)
    sequence = bags.read(bag, LEFT, RIGHT, calibration=flight["calibration"])
    assert len(sequence) == FRAMES - 1 and sequence.unpaired == 2
    assert list(sequence.stamps_ns) == [s for k, s in enumerate(stamps) if k != 4]
    got = list(sequence.pairs)
    assert len(got) == FRAMES - 1
    np.testing.assert_array_equal(got[4][0], flight["pairs"][5][0])
    np.testing.assert_array_equal(got[4][1], flight["pairs"][5][1])
    out = tmp_path / "est.csv"
    assert main(["odometry", "--bag", str(bag), "--left-topic", LEFT, "--right-topic", RIGHT,
                 "--calib", str(flight["folder"] / "calib.yaml"), "--out", str(out)]) == 0
    assert "2 frames without a partner" in capsys.readouterr().out
    assert [float(r["dt"]) for r in read_rows(out)][3] == pytest.approx(0.4)


def test_a_wrong_topic_or_no_camera_info_is_refused_in_one_line(flight, tmp_path, refused):
    bag = bags.write(tmp_path / "plain.bag", flight["pairs"][:3], flight["stamps"][:3])
    args = ["odometry", "--bag", str(bag), "--left-topic", LEFT, "--right-topic", RIGHT,
            "--out", str(tmp_path / "est.csv")]
    assert "/stereo/left/camera_info" in refused(args)
    assert "give the rig's --calib" in refused(args)
    wrong = list(args)
    wrong[wrong.index(RIGHT)] = "/cam1/image_raw"
    message = refused(wrong + ["--calib", str(flight["folder"] / "calib.yaml")])
    assert "no topic /cam1/image_raw" in message and RIGHT in message
    assert "does not exist" in refused(["odometry", "--bag", str(tmp_path / "x.bag"),
                                                       "--left-topic", LEFT, "--right-topic",
                                                       RIGHT, "--out", str(tmp_path / "e.csv")])
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
    assert "cannot read bag" in refused([*args[:2], str(tmp_path / "junk.bag"),
                                                        *args[3:]])
    assert "--left-topic" in refused(["odometry", "--bag", str(bag), "--out",
                                                     str(tmp_path / "e.csv")])


def test_stamps_that_go_back_are_refused(flight, tmp_path):
    """Header stamps out of order against the order the bag recorded them in."""
    stamps = flight["stamps"][:4].copy()
    header = stamps.copy()
    header[2], header[3] = stamps[3], stamps[2]
    bag = write_messages(tmp_path / "back.bag", [
        (side, header[k], stamps[k], image) for k, pair in enumerate(flight["pairs"][:4])
        for side, image in enumerate(pair)])
    with pytest.raises(RovlibError, match="stamps do not increase"):
        bags.read(bag, LEFT, RIGHT, calibration=flight["calibration"])


def test_an_undecodable_frame_is_an_invalid_row_not_a_crash(flight, tmp_path):
    pairs = [list(p) for p in flight["pairs"][:4]]
    pairs[2][0] = np.zeros((3, 5), np.uint8)  # an image of the wrong size
    bag = bags.write(tmp_path / "odd.bag", pairs, flight["stamps"][:4], flight["calibration"])
    sequence = bags.read(bag, LEFT, RIGHT)
    rows = odometry.run(sequence.pairs, sequence.calibration, stamps_ns=sequence.stamps_ns)
    assert len(rows) == 3 and not rows[1]["valid"] and not rows[2]["valid"]
    assert np.isfinite([r["u"] for r in rows]).all()


def test_the_camera_info_topic_sits_beside_the_image_topic():
    assert bags.info_topic("/cam0/image_raw") == "/cam0/camera_info"
    assert bags.info_topic("/cam0/image_raw/compressed") == "/cam0/camera_info"
    assert bags.info_topic("/a/b/image_rect") == "/a/b/camera_info"
