"""Where the live loop's stereo frames come from: the simulator, a recording, two cameras.

The loop of the paper's Fig. 11 reads one stereo pair every period (0.2 s). Every source here has
the same interface (``StereoSource``): ``read()`` returns a ``StereoFrame`` or ``None`` when
nothing was delivered this time (a dropped, unreadable or late frame), and never waits longer than
one camera frame, so the loop keeps its period and predicts across the gap (``rovlib.estimation.filters``).
``finished`` turns True when no more frames will come (a recording ran out, a camera stopped).

* ``SimulatedSource`` renders the pair at the pose of the loop's simulated vehicle.
* ``RecordingSource`` replays two image folders/globs (``rovlib simulate`` writes them, with a
  ``truth.csv`` attached per frame) or two video files.
* ``CameraSource`` reads two ``cv2.VideoCapture`` devices: both grabbed back to back, then
  decoded, so the pair is as close in time as the cameras allow; a pair whose grab stamps differ
  by more than ``max_skew_s`` is delivered but flagged ``synchronised=False`` (the paper's rig has
  no hardware trigger either; the stereo match assumes both views see the same instant).
* ``ThreadedSource`` wraps any source (cameras above all) in a background reader, so that
  ``read`` never waits: the newest frame or None.
* ``FaultySource`` wraps any source and injects faults (dropped, black, frozen camera) to test
  the loop's handling of them.

Images are delivered as 8-bit grey (H x W), the vision pipeline's input; a colour camera or video
is converted with ``cv2.cvtColor``.
"""

from __future__ import annotations

import glob
import math
import os
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rovlib.core import config
from rovlib.core.errors import RovlibError, require_positive
from rovlib.core.images import check_pair_numbers, read_gray

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
SIDES = ("left", "right")


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """One stereo pair: index and time on the source's clock (s), the two grey images, the
    time each view was taken (s, same clock), whether they count as simultaneous, a status
    ("ok" or a short reason) and the ground truth if the source knows it."""

    index: int
    t: float
    left: np.ndarray
    right: np.ndarray
    left_stamp: float
    right_stamp: float
    synchronised: bool = True
    status: str = "ok"
    truth: object = None

    @property
    def skew_s(self) -> float:
        """right stamp − left stamp (s)."""
        return self.right_stamp - self.left_stamp


@dataclass
class SourceStats:
    """Counts kept by a source: reads, frames delivered, dropped (``read`` gave None), delivered
    but unsynchronised, and the faults a ``FaultySource`` injected."""

    reads: int = 0
    delivered: int = 0
    dropped: int = 0
    unsynchronised: int = 0
    injected_drop: int = 0
    injected_black: int = 0
    injected_stuck: int = 0
    skipped: int = 0  # ThreadedSource: frames replaced by a newer one before the loop read them


class StereoSource:
    """The interface of every source (see the module docstring). Subclasses implement
    ``_read``; ``read`` keeps the counts."""

    def __init__(self) -> None:
        self.stats = SourceStats()
        self.finished = False
        self.status = "ok"  # why the source finished, once it has

    def read(self) -> StereoFrame | None:
        """The next stereo frame, or None if none was delivered this time (see ``finished``)."""
        if self.finished:
            return None
        self.stats.reads += 1
        frame = self._read()
        if frame is None:
            if not self.finished:
                self.stats.dropped += 1
            return None
        self.stats.delivered += 1
        if not frame.synchronised:
            self.stats.unsynchronised += 1
        return frame

    def _read(self) -> StereoFrame | None:
        raise NotImplementedError

    def _finish(self, status: str) -> None:
        self.finished, self.status = True, status

    def close(self) -> None:
        """Release files or devices (idempotent)."""
        self.finished = True

    def __iter__(self):
        """The frames delivered until the source finishes (drops skipped): for offline replay.
        On a live camera this loops as long as the camera runs."""
        while not self.finished:
            frame = self.read()
            if frame is not None:
                yield frame

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    return np.ascontiguousarray(image, dtype=np.uint8) if image.dtype != np.uint8 else image


class SimulatedSource(StereoSource):
    """The simulated rig (``rovlib.sim.camera.StereoCamera``) rendering at ``pose()``, the
    vehicle pose eta the loop's simulator gives at each read; ``truth`` is the RenderTruth.

    Time is ``clock()`` if given, else index × ``period_s``. Both views are rendered at the same
    instant (stamps equal), unless the camera's condition makes the right one late
    (``StereoCamera.trigger_skew_s``): then the right stamp is that much later, and the pair is
    still delivered as synchronised (the rig believes it is triggered; the method gets the skewed
    pair). A camera with an exposure time or a trigger skew needs ``twist()``, the vehicle's body
    twist ν, too. A render that fails (camera above the surface...) raises: that is a broken
    simulation, not a lost frame.
    """

    def __init__(self, camera, pose: Callable[[], np.ndarray],
                 period_s: float = config.LOOP_PERIOD_S,
                 clock: Callable[[], float] | None = None,
                 twist: Callable[[], np.ndarray] | None = None):
        super().__init__()
        if not callable(pose):
            raise RovlibError(f"pose must be a callable giving the vehicle pose, got "
                              f"{type(pose).__name__}")
        if twist is not None and not callable(twist):
            raise RovlibError(f"twist must be a callable giving the body twist, got "
                              f"{type(twist).__name__}")
        if twist is None and getattr(camera, "timed", False):
            raise RovlibError("this camera has an exposure time or a trigger skew: give "
                              "SimulatedSource the vehicle's body twist too (twist=...)")
        self.camera, self.pose, self.clock, self.twist = camera, pose, clock, twist
        self.period_s = require_positive("period_s", period_s)
        self._index = 0

    def _read(self) -> StereoFrame:
        index = self._index
        self._index += 1
        t = float(self.clock()) if self.clock is not None else index * self.period_s
        if self.twist is None:
            left, right, truth = self.camera.render(self.pose())
        else:
            left, right, truth = self.camera.render(self.pose(), nu=self.twist())
        right_t = t + getattr(self.camera, "trigger_skew_s", 0.0)
        return StereoFrame(index, t, left, right, t, right_t, True, "ok", truth)


class RecordingSource(StereoSource):
    """A stereo recording replayed frame by frame: two image folders or globs (paired in sorted
    name order) or two video files.

    ``truth.csv`` (``rovlib.recordings.sequences.read_truth``) is looked for in the left folder and its parent
    (``truth="auto"``), or given as a path, or skipped (``truth=None``); frame k gets row k as a
    dict of floats (the last frame of a ``rovlib simulate`` folder has none: its rows are the
    intervals k -> k+1). Time t = index / rate, the rate being ``rate_hz``, else the one in
    truth.csv, else the video's, else ``config.FRAME_RATE_HZ``. Frames are served as fast as
    ``read`` is called (no pacing). An unreadable frame is dropped (None, counted, its error in
    ``last_error``); the end sets ``finished``.
    """

    def __init__(self, left, right, rate_hz: float | None = None, truth="auto",
                 max_failures: int = 25):
        super().__init__()
        self.rate_hz = None if rate_hz is None else require_positive("rate_hz", rate_hz)
        self.max_failures = int(require_positive("max_failures", max_failures))
        self.last_error = ""
        self._index = 0
        self._failures = 0
        self._captures = None
        videos = [_is_video(p) for p in (left, right)]
        if any(videos) and not all(videos):
            raise RovlibError(f"left {left} and right {right} must both be videos or both images")
        if all(videos):
            self._captures = [_open_video(side, p) for side, p in zip(SIDES, (left, right))]
            counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) for c in self._captures]
            if min(counts) > 0 and counts[0] != counts[1]:
                self.close()
                raise RovlibError(f"{counts[0]} frames in left video {left} but {counts[1]} in "
                                  f"right video {right}: they must pair up one to one")
            self.length = min(counts) if min(counts) > 0 else None
            fps = self._captures[0].get(cv2.CAP_PROP_FPS)
            folder = Path(left).parent
        else:
            self._files = [_image_files(side, p) for side, p in zip(SIDES, (left, right))]
            if len(self._files[0]) != len(self._files[1]):
                raise RovlibError(f"{len(self._files[0])} left images ({left}) but "
                                  f"{len(self._files[1])} right images ({right}): they must pair "
                                  f"up one to one")
            check_pair_numbers(*self._files)
            self.length = len(self._files[0])
            fps = 0.0
            folder = Path(self._files[0][0]).parent
        self.truth_path, self.truth = self._load_truth(truth, folder)
        if self.rate_hz is None:
            if self.truth is not None and len(self.truth["t"]) > 1:
                self.rate_hz = 1.0 / float(np.median(np.diff(self.truth["t"])))
            elif fps > 0 and math.isfinite(fps):
                self.rate_hz = float(fps)
            else:
                self.rate_hz = config.FRAME_RATE_HZ

    @property
    def first_pair(self) -> tuple[str, str] | None:
        """The first left and right image files (None for videos): what a caller checks against
        the calibration before a run."""
        return None if self._captures is not None else (self._files[0][0], self._files[1][0])

    def _load_truth(self, truth, folder: Path):
        from rovlib.recordings.sequences import read_truth  # the truth.csv contract (not the simulator)

        if truth is None:
            return None, None
        if truth == "auto":
            found = [p for p in (folder / "truth.csv", folder.parent / "truth.csv") if p.is_file()]
            if not found:
                return None, None
            truth = found[0]
        truth = Path(truth)
        if not truth.is_file():
            raise RovlibError(f"truth file {truth} does not exist")
        try:
            columns = read_truth(truth)
        except (KeyError, ValueError, OSError) as error:
            if isinstance(error, RovlibError):
                raise
            raise RovlibError(f"cannot read truth file {truth}: {error}") from None
        rows = len(columns["t"]) if "t" in columns else 0
        if "t" not in columns or (self.length is not None and rows not in (self.length - 1,
                                                                            self.length)):
            raise RovlibError(f"truth file {truth} has {rows} rows for {self.length} frames "
                              f"(expected one per frame or per interval)")
        return truth, columns

    def _truth_row(self, index: int):
        if self.truth is None or index >= len(self.truth["t"]):
            return None
        return {key: float(values[index]) for key, values in self.truth.items()}

    def _read(self) -> StereoFrame | None:
        index = self._index
        if self.length is not None and index >= self.length:
            self._finish("end of recording")
            return None
        try:
            left, right = self._images(index)
        except RovlibError as error:
            self.last_error = f"frame {index}: {error}"
            left = right = None
        if left is None:
            self._failures += 1
            if self._captures is not None and (self.length is None
                                               or self._failures >= self.max_failures):
                self._finish("end of recording" if self.length is None else
                             f"{self._failures} unreadable frames in a row")
            self._index += 1
            return None
        self._failures = 0
        self._index += 1
        t = index / self.rate_hz
        return StereoFrame(index, t, left, right, t, t, True, "ok", self._truth_row(index))

    def _images(self, index: int):
        if self._captures is None:
            return read_gray(self._files[0][index]), read_gray(self._files[1][index])
        images = []
        for side, capture in zip(SIDES, self._captures):
            ok, image = capture.read()
            if not ok or image is None:
                raise RovlibError(f"{side} video gave no frame")
            images.append(_gray(image))
        return images

    def close(self) -> None:
        for capture in self._captures or ():  # None: an image recording, nothing to release
            capture.release()
        super().close()


def _is_video(path) -> bool:
    path = Path(os.path.expanduser(str(path)))
    return path.is_file() and path.suffix.lower() not in IMAGE_SUFFIXES


def _image_files(side: str, pattern) -> list[str]:
    pattern = os.path.expanduser(str(pattern))
    if os.path.isdir(pattern):
        files = sorted(str(p) for p in Path(pattern).iterdir()
                       if p.suffix.lower() in IMAGE_SUFFIXES)
    else:
        files = sorted(glob.glob(pattern))
    if not files:
        raise RovlibError(f"no {side} images in {pattern!r}")
    return files


def _open_video(side: str, path) -> cv2.VideoCapture:
    capture = cv2.VideoCapture(os.path.expanduser(str(path)))
    if not capture.isOpened():
        raise RovlibError(f"cannot open {side} video {path}")
    return capture


class CameraSource(StereoSource):
    """Two cameras, each a ``cv2.VideoCapture`` of a device index or a URL/path.

    Per read both are ``grab()``-ed back to back (the exposure instants as close as two
    untriggered cameras allow), then ``retrieve()``-d (decoding after both grabs keeps it out of
    the skew). Stamps: ``CAP_PROP_POS_MSEC`` when both backends give a positive one
    (``stamps="auto"`` or ``"backend"``; V4L2 gives the driver's buffer time), else
    ``time.monotonic()`` as each grab returns (``"host"``), relative to opening; "auto" decides
    per frame, so both stamps of a pair are always on one clock but consecutive pairs may not be
    (a video file's frame 0 at position 0 gets host stamps). ``t`` is always the host time of the
    left grab. A pair with
    |left − right| > ``max_skew_s`` is delivered with ``synchronised=False``. A camera that
    delivers nothing → None (counted); after ``max_failures`` such reads in a row the source
    finishes with status "<side> camera stopped delivering". ``image_size`` (W, H) is requested
    from both devices and checked on every frame (a frame of another size is dropped: the
    calibration holds for one size only).

    ``grab`` waits for the camera's next frame (a device that hangs, for the driver's timeout):
    in a live loop wrap the source in ``ThreadedSource`` so that only a background thread
    waits. ``capture`` makes the VideoCapture
    (tests pass fakes with grab/retrieve/get/isOpened/release).
    """

    def __init__(self, left_device, right_device, max_skew_s: float = 0.010,
                 image_size: tuple[int, int] | None = None, max_failures: int = 10,
                 stamps: str = "auto", capture: Callable = cv2.VideoCapture):
        super().__init__()
        self.max_skew_s = require_positive("max_skew_s", max_skew_s)
        self.max_failures = int(require_positive("max_failures", max_failures))
        if stamps not in ("auto", "backend", "host"):
            raise RovlibError(f"stamps must be 'auto', 'backend' or 'host', got {stamps!r}")
        self.stamps = stamps
        self.image_size = None if image_size is None else tuple(int(v) for v in image_size)
        if self.image_size is not None and (len(self.image_size) != 2 or min(self.image_size) < 1):
            raise RovlibError(f"image_size must be (width, height) > 0, got {image_size!r}")
        self.devices = (left_device, right_device)
        self._captures = []
        for side, device in zip(SIDES, self.devices):
            cap = capture(device)
            if not cap.isOpened():
                self.close()
                raise RovlibError(f"cannot open {side} camera {device!r}")
            self._captures.append(cap)
            if self.image_size is not None:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.image_size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.image_size[1])
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queued one (V4L2)
        self._failures = [0, 0]
        self._index = 0
        self._opened = time.monotonic()
        self.last_error = ""

    def _read(self) -> StereoFrame | None:
        host, grabbed = [], []
        for cap in self._captures:
            grabbed.append(bool(cap.grab()))
            host.append(time.monotonic() - self._opened)
        images = []
        for k, (side, cap) in enumerate(zip(SIDES, self._captures)):
            image = None
            if grabbed[k]:
                ok, image = cap.retrieve()
                image = image if ok and image is not None and image.size else None
            if image is not None and self.image_size is not None and \
                    image.shape[1::-1] != self.image_size:
                self.last_error = (f"{side} camera {self.devices[k]!r} gave "
                                   f"{image.shape[1]}x{image.shape[0]}, expected "
                                   f"{self.image_size[0]}x{self.image_size[1]}")
                image = None
            self._failures[k] = 0 if image is not None else self._failures[k] + 1
            images.append(image)
        stopped = [side for k, side in enumerate(SIDES) if self._failures[k] >= self.max_failures]
        if stopped:
            self.stats.dropped += 1  # this read failed too (the base class counts no final read)
            self._finish(f"{' and '.join(stopped)} camera{'s' * (len(stopped) - 1)} "
                         f"stopped delivering")
        if any(image is None for image in images):
            return None
        stamps = host
        if self.stamps != "host":
            backend = [cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3 for cap in self._captures]
            if all(s > 0 and math.isfinite(s) for s in backend):
                stamps = backend
            elif self.stamps == "backend":
                stamps = [math.nan, math.nan]
        skew = abs(stamps[1] - stamps[0])
        synchronised = bool(skew <= self.max_skew_s)  # NaN stamps: not synchronised
        status = "ok" if synchronised else f"unsynchronised: skew {skew * 1e3:.1f} ms"
        index = self._index
        self._index += 1
        return StereoFrame(index, host[0], _gray(images[0]), _gray(images[1]), stamps[0],
                           stamps[1], synchronised, status, None)

    def close(self) -> None:
        for cap in self._captures:
            cap.release()
        self._captures = []
        super().close()


class ThreadedSource(StereoSource):
    """``source`` read continuously by a background thread; ``read`` returns at once with the
    newest frame not yet returned, or None if none has arrived since the last read.

    This is how a live loop should hold cameras: a ``CameraSource`` grab waits for the next
    camera frame (and a hanging device for the driver's timeout), which would stall the loop;
    here only the thread waits. Frames that arrive faster than the loop reads them are replaced
    by newer ones (``stats.skipped``): the loop always works on the latest view, never on a
    queue. ``finished`` once the wrapped source has finished and its last frame was read.
    """

    def __init__(self, source: StereoSource):
        import threading

        super().__init__()
        self.source = source
        self._lock = threading.Lock()
        self._latest: StereoFrame | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rovlib-source", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set() and not self.source.finished:
            frame = self.source.read()
            if frame is not None:
                with self._lock:
                    if self._latest is not None:
                        self.stats.skipped += 1
                    self._latest = frame

    def _read(self) -> StereoFrame | None:
        with self._lock:
            frame, self._latest = self._latest, None
        if frame is None and self.source.finished:
            self._finish(self.source.status)
        return frame

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.source.close()
        super().close()


class FaultySource(StereoSource):
    """``source`` with injected faults, to test the loop: ``drop`` (the frame is lost: None),
    ``black`` (both views all zero) and ``stuck`` (camera ``stuck_side`` repeats its previous
    image: a frozen camera). Each is a collection of frame indices (``StereoFrame.index`` of the
    wrapped source) or a probability per frame drawn from ``seed``. ``stats`` counts what was
    delivered and each injected fault; the wrapped source keeps its own.
    """

    def __init__(self, source: StereoSource, drop=(), black=(), stuck=(), seed: int = 0,
                 stuck_side: str = "right"):
        super().__init__()
        if stuck_side not in SIDES:
            raise RovlibError(f"stuck_side must be 'left' or 'right', got {stuck_side!r}")
        self.source, self.stuck_side = source, stuck_side
        self.faults = {name: _fault(name, value) for name, value in
                       (("drop", drop), ("black", black), ("stuck", stuck))}
        self.rng = np.random.default_rng(seed)
        self._previous = None  # the stuck side's last delivered image

    def _hit(self, name: str, index: int, draw: float) -> bool:
        fault = self.faults[name]
        return draw < fault if isinstance(fault, float) else index in fault

    def _read(self) -> StereoFrame | None:
        frame = self.source.read()
        if self.source.finished and frame is None:
            self._finish(self.source.status)
            return None
        if frame is None:
            return None
        draws = self.rng.random(3)  # always three draws: the faults do not shift each other
        if self._hit("drop", frame.index, draws[0]):
            self.stats.injected_drop += 1
            return None
        left, right, status = frame.left, frame.right, frame.status
        if self._hit("stuck", frame.index, draws[2]) and self._previous is not None:
            self.stats.injected_stuck += 1
            left, right = (self._previous, right) if self.stuck_side == "left" else \
                (left, self._previous)
            status = f"{self.stuck_side} stuck (injected)"
        self._previous = left if self.stuck_side == "left" else right
        if self._hit("black", frame.index, draws[1]):
            self.stats.injected_black += 1
            left, right = np.zeros_like(left), np.zeros_like(right)
            status = "black (injected)"
        return StereoFrame(frame.index, frame.t, left, right, frame.left_stamp, frame.right_stamp,
                           frame.synchronised, status, frame.truth)

    def close(self) -> None:
        self.source.close()
        super().close()


def _fault(name: str, value):
    if isinstance(value, (float, np.floating)) and not isinstance(value, bool):
        if not 0.0 <= value <= 1.0:
            raise RovlibError(f"{name} probability must be in [0, 1], got {value!r}")
        return float(value)
    if isinstance(value, Collection) and not isinstance(value, str):
        try:
            return frozenset(int(i) for i in value)
        except (TypeError, ValueError):
            pass
    raise RovlibError(f"{name} must be frame indices or a probability in [0, 1], got {value!r}")
