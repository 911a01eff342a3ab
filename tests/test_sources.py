"""Stereo sources: recordings against their files, cameras through fakes and video files, faults."""

import time

import cv2
import numpy as np
import pytest

from rovlib.core.errors import RovlibError
from rovlib.core.images import read_gray
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.live import sources
from rovlib.live.sources import (CameraSource, FaultySource, RecordingSource, SimulatedSource,
                            StereoFrame, StereoSource)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "run"
    recording.simulate(missions.scenario("combined"), out, duration=2.0, rate_hz=5.0,
                       progress=False)
    return out


def write_video(path, frames, fps=5.0):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


def ramp_frames(n, offset=0, shape=(48, 64)):
    """Frames of flat grey level 20 k + offset: JPEG keeps a flat level to within a few DN."""
    return [np.full(shape, 20 * k + offset, np.uint8) for k in range(n)]


def test_recording_folder_gives_the_png_pixels_and_the_truth_rows(recorded):
    files = sorted((recorded / "left").glob("*.png"))
    truth = recording.read_truth(recorded / "truth.csv")
    assert len(files) == 11 and len(truth["t"]) == 10
    with RecordingSource(recorded / "left", recorded / "right") as source:
        frames = list(source)
        assert source.finished and source.read() is None
        assert source.stats.delivered == 11 and source.stats.dropped == 0
    assert [f.index for f in frames] == list(range(11))
    for k, frame in enumerate(frames):
        np.testing.assert_array_equal(frame.left, read_gray(files[k]))
        np.testing.assert_array_equal(frame.right, read_gray(recorded / "right" / files[k].name))
        assert frame.t == pytest.approx(k / 5.0) and frame.synchronised
        if k < 10:
            assert frame.truth["distance_m"] == truth["distance_m"][k]
            assert frame.truth["t"] == pytest.approx(frame.t)
        else:
            assert frame.truth is None  # truth rows are the intervals k -> k+1
    # a glob works too, and no truth when asked for none
    with RecordingSource(f"{recorded}/left/*.png", f"{recorded}/right/*.png", truth=None) as s:
        assert s.read().truth is None


def test_recording_drops_an_unreadable_frame_and_names_mismatched_counts(recorded, tmp_path):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for k in range(3):
            (tmp_path / side / f"{k}.png").write_bytes((recorded / side / f"000{k}.png").read_bytes())
    (tmp_path / "left" / "1.png").write_bytes(b"not a png")
    with RecordingSource(tmp_path / "left", tmp_path / "right", rate_hz=10) as source:
        got = [source.read() for _ in range(4)]
    assert got[0].index == 0 and got[1] is None and got[2].index == 2 and got[2].t == 0.2
    assert got[3] is None and source.finished and source.stats.dropped == 1
    assert "1.png" in source.last_error
    (tmp_path / "right" / "3.png").write_bytes((recorded / "right" / "0003.png").read_bytes())
    with pytest.raises(RovlibError, match=r"3 left images .* but 4 right images"):
        RecordingSource(tmp_path / "left", tmp_path / "right")
    with pytest.raises(RovlibError, match="no left images"):
        RecordingSource(tmp_path / "nothing", tmp_path / "right")


def test_two_videos(tmp_path):
    left = write_video(tmp_path / "left.avi", ramp_frames(6))
    right = write_video(tmp_path / "right.avi", ramp_frames(6, offset=5))
    with RecordingSource(left, right) as source:
        frames = list(source)
    assert len(frames) == 6 and source.finished and source.stats.dropped == 0
    assert source.rate_hz == pytest.approx(5.0)  # the video's own rate
    for k, frame in enumerate(frames):
        assert frame.left.dtype == np.uint8 and frame.left.ndim == 2
        assert abs(float(frame.left.mean()) - 20 * k) < 3
        assert abs(float(frame.right.mean()) - 20 * k - 5) < 3
    write_video(tmp_path / "short.avi", ramp_frames(4))
    with pytest.raises(RovlibError, match=r"6 frames in left video .* but 4 in right"):
        RecordingSource(left, tmp_path / "short.avi")


def test_camera_source_on_two_video_files(tmp_path):
    left = write_video(tmp_path / "left.avi", ramp_frames(5))
    right = write_video(tmp_path / "right.avi", ramp_frames(5, offset=5))
    with CameraSource(str(left), str(right), max_failures=2) as source:
        frames = [source.read() for _ in range(7)]
    assert all(f is not None for f in frames[:5]) and frames[5] is None
    assert source.finished and source.status == "left and right cameras stopped delivering"
    assert all(f.synchronised for f in frames[:5])
    # file backends give the frame's position as its stamp (frame k of a 5 Hz file: k / 5 s);
    # frame 0 at position 0 falls back to the host clock
    assert [f.left_stamp for f in frames[1:5]] == pytest.approx([0.2, 0.4, 0.6, 0.8])
    assert [f.right_stamp for f in frames[1:5]] == pytest.approx([0.2, 0.4, 0.6, 0.8])
    assert 0 <= frames[0].t < frames[1].t < frames[4].t  # t: host clock since opening
    assert abs(float(frames[2].right.mean()) - 45) < 3
    with pytest.raises(RovlibError, match="cannot open right camera .*missing.avi"):
        CameraSource(str(left), str(tmp_path / "missing.avi"))
    with CameraSource(str(left), str(right), image_size=(320, 240), max_failures=1) as source:
        assert source.read() is None and "expected 320x240" in source.last_error


class FakeCapture:
    """grab/retrieve/get like cv2.VideoCapture: ``delay`` s per grab, stops after ``frames``."""

    def __init__(self, frames=100, delay=0.0, msec=0.0, value=7):
        self.frames, self.delay, self.msec, self.value, self.grabs = frames, delay, msec, value, 0

    def isOpened(self):
        return True

    def set(self, prop, value):
        return False

    def grab(self):
        time.sleep(self.delay)
        self.grabs += 1
        return self.grabs <= self.frames

    def retrieve(self):
        return True, np.full((4, 6, 3), self.value, np.uint8)

    def get(self, prop):
        return self.msec * self.grabs if prop == cv2.CAP_PROP_POS_MSEC else 0.0

    def release(self):
        pass


def test_camera_skew_flag_and_a_camera_that_stops():
    fakes = {"L": FakeCapture(), "R": FakeCapture(delay=0.03)}  # the right grab takes 30 ms
    with CameraSource("L", "R", max_skew_s=0.010, capture=fakes.get) as source:
        frame = source.read()
    assert frame.left.shape == (4, 6) and frame.left[0, 0] == 7
    assert not frame.synchronised and frame.skew_s > 0.02 and "unsynchronised" in frame.status
    assert source.stats.unsynchronised == 1 and source.stats.delivered == 1
    fakes = {"L": FakeCapture(), "R": FakeCapture(delay=0.03)}
    with CameraSource("L", "R", max_skew_s=0.050, capture=fakes.get) as source:
        assert source.read().synchronised
    # backend stamps (ms) are used when both give them: 40 ms apart per grab here
    fakes = {"L": FakeCapture(msec=100.0), "R": FakeCapture(msec=140.0)}
    with CameraSource("L", "R", capture=fakes.get) as source:
        frame = source.read()
    assert frame.left_stamp == pytest.approx(0.1) and frame.right_stamp == pytest.approx(0.14)
    assert not frame.synchronised
    fakes = {"L": FakeCapture(), "R": FakeCapture(frames=2)}
    with CameraSource("L", "R", max_failures=3, capture=fakes.get) as source:
        results = [source.read() for _ in range(6)]
    assert results[:2] != [None, None] and results[2:] == [None] * 4
    assert source.finished and source.status == "right camera stopped delivering"
    assert source.stats.dropped == 3 and source.stats.delivered == 2


class Closed(FakeCapture):
    def isOpened(self):
        return False


def test_a_device_that_does_not_open_is_named():
    with pytest.raises(RovlibError, match="cannot open left camera 3"):
        CameraSource(3, 4, capture=lambda device: Closed())


class Counter(StereoSource):
    """A source of n frames whose images carry their number: left k + 1, right k + 101."""

    def __init__(self, n):
        super().__init__()
        self.n, self.k = n, 0

    def _read(self):
        if self.k >= self.n:
            self._finish("end of recording")
            return None
        self.k += 1
        image = np.full((2, 2), self.k, np.uint8)
        return StereoFrame(self.k - 1, 0.2 * (self.k - 1), image, image + 100, 0.0, 0.0)


def test_faulty_source_injects_and_counts():
    with FaultySource(Counter(10), drop=[2, 5], black=[3], stuck=[6, 7]) as source:
        frames = [source.read() for _ in range(11)]
    assert frames[2] is None and frames[5] is None and frames[10] is None
    assert not frames[3].left.any() and frames[3].status == "black (injected)"
    # right frozen at frame 6 and 7: it repeats frame 5's image... frame 5 was dropped, so 4's
    assert frames[6].right[0, 0] == frames[4].right[0, 0] == frames[7].right[0, 0]
    assert frames[6].left[0, 0] == 7 and frames[6].status == "right stuck (injected)"
    assert frames[8].right[0, 0] == 109
    stats = source.stats
    assert (stats.injected_drop, stats.injected_black, stats.injected_stuck) == (2, 1, 2)
    assert stats.delivered == 8 and stats.dropped == 2 and source.finished
    assert source.status == "end of recording"
    # probabilities are seeded: the same seed drops the same frames
    runs = []
    for _ in range(2):
        source = FaultySource(Counter(200), drop=0.3, seed=4)
        runs.append([f is None for f in (source.read() for _ in range(200))])
    assert runs[0] == runs[1] and 40 < sum(runs[0]) < 80
    with pytest.raises(RovlibError, match="drop probability must be in"):
        FaultySource(Counter(1), drop=1.5)


def test_simulated_source_renders_at_the_pose_it_is_given():
    camera = recording.build_camera()
    eta = recording.start_pose(camera, missions.scenario("combined"))
    poses = iter([eta, eta + [0.05, 0, 0, 0, 0, 0]])
    with SimulatedSource(camera, lambda: next(poses)) as source:
        first, second = source.read(), source.read()
    assert first.index == 0 and second.t == pytest.approx(0.2)
    np.testing.assert_allclose(second.truth.eta, eta + [0.05, 0, 0, 0, 0, 0])
    assert first.left.shape == camera.image_size[::-1] and first.left.dtype == np.uint8
    assert not np.array_equal(first.left, second.left)


class _SlowSource(sources.StereoSource):
    """A camera whose every frame takes ``seconds`` to arrive, for ``count`` frames."""

    def __init__(self, seconds, count):
        super().__init__()
        self.seconds, self.count, self.index = seconds, count, 0

    def _read(self):
        if self.index >= self.count:
            self._finish("stopped delivering")
            return None
        time.sleep(self.seconds)
        image = np.full((4, 6), self.index, np.uint8)
        self.index += 1
        return sources.StereoFrame(self.index - 1, 0.1 * self.index, image, image, 0.0, 0.0)


def test_threaded_source_never_waits_and_gives_the_newest_frame():
    slow = sources.ThreadedSource(_SlowSource(0.5, 2))
    started = time.monotonic()
    assert slow.read() is None  # the first frame is still on its way: no waiting for it
    assert time.monotonic() - started < 0.2
    time.sleep(1.3)
    frame = slow.read()
    assert frame is not None and frame.index == 1  # the newest; frame 0 was replaced
    assert slow.stats.skipped == 1
    assert slow.read() is None and slow.finished and slow.status == "stopped delivering"
    slow.close()
