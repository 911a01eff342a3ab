"""The real ORB-SLAM3 as an external peer: rovlib's side of the pipe (MIT; the peer is GPL-3.0).

ORB-SLAM3 (Campos et al., IEEE T-RO 37(6), 2021) is GPL-3.0-only. rovlib never imports it: the
code that does lives in ``peers/orbslam3/`` under its own licence and runs in its own environment
(``.venv-peers``, ``make peers``) as a separate process, and this module talks to it through a pipe.
rovlib works without it; ``peer_python`` says why it cannot run when it cannot.

**The protocol** (also in ``peers/orbslam3/README.md``). The client writes requests to the peer's
stdin, each one line of JSON, and reads one line of JSON per request from its stdout:

- ``{"op": "init", "mode": "stereo", "vocabulary": PATH, "settings": PATH, "axis": [x, y, z]}``
  loads the vocabulary and settings (about a second); the reply has ``load_s``. ``mode`` is
  ``stereo`` (this module), ``monocular`` or ``imu_monocular`` (``rovlib.methods.orbslam3_mono``).
- ``{"op": "track", "t": SECONDS, "width": W, "height": H, "images": 2}`` followed by W·H bytes of
  the left image and W·H of the right (grey uint8, row-major; a monocular mode sends one image and
  may add ``"imu": [[t, gx, gy, gz, ax, ay, az], ...]``, the samples since the last frame). The
  reply: ``t``, ``state`` (ORB-SLAM3's tracking state: ``OK``, ``NOT_INITIALIZED``,
  ``RECENTLY_LOST``, ``LOST``, ...), ``pose_cw`` (16 numbers, the 4x4 world-to-camera pose of the
  camera ORB-SLAM3 sees, row-major, or null), ``n_tracked`` (map points tracked in this frame),
  ``median_depth_m`` (median depth of those points along ``axis``, in that camera's frame, or
  null), ``map_changed`` (a loop closure, map merge or global bundle adjustment since the last
  reply, after which the previous pose is no longer in the same world frame), ``track_ms`` (wall
  time of the track call in the peer) and ``cpu_s`` (the peer process's CPU time so far, all its
  threads).
- ``{"op": "shutdown"}`` stops ORB-SLAM3's threads; the peer replies and exits. End of input does
  the same.

A reply with ``ok: false`` carries ``error``. ORB-SLAM3's own log (it prints to stdout) goes to
the peer's stderr, which the client writes to a log file (``log_path``).

**What is fed.** The client rectifies each pair with rovlib's own calibration maps
(``rovlib.calibration.rectification.Rectifier``) and gives ORB-SLAM3 the rectified pair as two distortion-free
PinHole cameras (``Camera.type: Rectified`` is reported to crash). ORB-SLAM3's poses are then those
of the *rectified* left camera; its twist is rotated back into the real left camera by R1ᵀ (R1
turns the left camera into the rectified one: docs/design.md, § Frames), and the depth of map
points is taken along the real left optical axis, R1 e_z in rectified coordinates.

**What comes back** is a ``rovlib.vision.pipeline.Estimate`` per frame, like the vision pipeline's: the
left camera's mean twist since the previous frame in its own frame (u, v, w, p, q, r; the SE(3)
logarithm of the relative pose over Δt, the convention of ``truth.csv``, ``rovlib.sim.recording``)
and the distance from the bottom (where the left optical axis meets the plane fitted robustly to
the tracked map points, ``rovlib.vision.pipeline.bottom_distance``, as for rovlib's own methods). A frame is invalid, with finite zeros and a
reason, when ORB-SLAM3 is not tracking (``state``), when the previous frame had no pose (a new map
after a loss has a new world frame, so a loss always costs the next interval too), when the map
changed under the previous pose (``map_changed``), when the peer replies with an error, or when the peer process has exited, crashed or not answered within
``timeout_s`` (it is then killed, and every later frame is invalid with the same reason): never
an exception into the loop, never NaN.

Its ``timings_ms`` carry ``rectify`` (rovlib's rectification), ``peer`` (the round trip through
the pipe: the time the caller waits for ORB-SLAM3), ``total`` and ``peer_cpu`` (the peer
process's CPU time for this frame over all its threads, ORB-SLAM3's local mapping included; NaN
when the peer is gone).

**Settings** (``write_settings``) are ORB-SLAM3 1.0 settings from any rovlib calibration. Loop
closing is off (``loopClosing: 0``): the simulated seabed repeats every 1.584 m
(``rovlib.sim.scene.euvp_texture``) and ORB-SLAM3 finds false loops on it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rovlib.core import config, kinematics
from rovlib.calibration.rectification import StereoCalibration, require_pinhole
from rovlib.core.errors import RovlibError, require_positive
from rovlib.vision.pipeline import Estimate, bottom_distance

ROOT = Path(__file__).resolve().parents[2]
PEER_DIR = ROOT / "peers" / "orbslam3"
SERVER = PEER_DIR / "server.py"
VOCABULARY_BUILDER = PEER_DIR / "vocabulary.py"
TRACKING_STATES = ("OK",)  # states whose pose is a tracked one (RECENTLY_LOST is a prediction)

ORB_EXTRACTOR = {"nFeatures": 1200, "scaleFactor": 1.2, "nLevels": 8, "iniThFAST": 20,
                 "minThFAST": 7}
VIEWER = {"KeyFrameSize": 0.05, "KeyFrameLineWidth": 1.0, "GraphLineWidth": 0.9,
          "PointSize": 2.0, "CameraSize": 0.08, "CameraLineWidth": 3.0, "ViewpointX": 0.0,
          "ViewpointY": -0.7, "ViewpointZ": -1.8, "ViewpointF": 500.0, "imageViewScale": 1.0}
THRESHOLD_DEPTH_BASELINES = 40.0  # Stereo.ThDepth: points nearer than 40 b (4 m) are "close"


def peer_python() -> tuple[Path | None, str]:
    """(the peer's interpreter, "") or (None, why there is none): ``ROVLIB_PEER_PYTHON``, else
    ``.venv-peers/bin/python`` at the top of the repository (``make peers``)."""
    override = os.environ.get("ROVLIB_PEER_PYTHON")
    python = Path(override) if override else ROOT / ".venv-peers" / "bin" / "python"
    if not python.exists():
        return None, (f"no ORB-SLAM3 peer interpreter at {python} (run make peers; it needs "
                      f"Python 3.11 on Linux x86_64 and PyPI)")
    if not override and not (ROOT / ".venv-peers" / ".installed-stamp").exists():
        return None, "the ORB-SLAM3 peer environment .venv-peers is incomplete (run make peers)"
    return python, ""


def _require_peer() -> Path:
    python, why = peer_python()
    if python is None:
        raise RovlibError(why)
    return python


def vocabulary(images, out_dir: str | os.PathLike, k: int = 10, levels: int = 5, seed: int = 0,
               timeout_s: float = 900.0) -> Path:
    """The peer's DBoW2 vocabulary built from ``images`` (files), cached in ``out_dir`` under a
    hash of the images and parameters (``peers/orbslam3/vocabulary.py``); built only when absent."""
    python = _require_peer()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", suffix=".txt", dir=out_dir, delete=False) as listing:
        listing.write("\n".join(str(p) for p in images))
    try:
        done = subprocess.run(
            [str(python), str(VOCABULARY_BUILDER), "--list", listing.name, "--out-dir",
             str(out_dir), "--k", str(k), "--levels", str(levels), "--seed", str(seed)],
            capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RovlibError(f"the vocabulary builder took more than {timeout_s:g} s") from None
    finally:
        os.unlink(listing.name)
    if done.returncode != 0:
        raise RovlibError(f"the vocabulary builder failed: {done.stderr.strip()[-500:]}")
    if done.stderr.strip():
        print(done.stderr.strip(), file=sys.stderr)
    return Path(done.stdout.strip().splitlines()[-1])


def peer_vocabulary(training_images: Callable[[Path], list[Path]],
                    folder: str | os.PathLike | None = None) -> Path:
    """ORB-SLAM3's vocabulary from ``training_images(folder)`` (the image files; they may be
    rendered into ``folder`` and cached there, ``rovlib.sim.vocabulary_frames.training_images``),
    built by the peer and cached in ``folder`` (default ``build/peers/`` of the repository:
    ``vocabulary``). Without the peer's environment a one-line ``RovlibError`` that names ``make
    peers``, before any image is asked for."""
    python, why = peer_python()
    if python is None:
        raise RovlibError(f"the ORB-SLAM3 peer is not installed: {why}")
    folder = Path(folder) if folder is not None else ROOT / "build" / "peers"
    return vocabulary(training_images(folder), folder)


def rectified_rig(calibration: StereoCalibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K1, K2, T) of the rectified pair: P1's and P2's intrinsics and x_r = x_l + T, T = (P2[0,3] /
    P2[0,0], 0, 0) (rotation I)."""
    P1, P2 = calibration.P1, calibration.P2
    return P1[:, :3].copy(), P2[:, :3].copy(), np.array([P2[0, 3] / P2[0, 0], 0.0, 0.0])


def settings_text(calibration: StereoCalibration, rate_hz: float = config.FRAME_RATE_HZ,
                  rectified: bool = True, loop_closing: bool = False) -> str:
    """ORB-SLAM3 1.0 settings for ``calibration`` (see the module docstring).

    ``rectified``: the cameras of the rectified pair without distortion (what this client feeds);
    otherwise the raw cameras with their distortion (k1, k2, p1, p2, k3) and the rig's [R|T], which
    ORB-SLAM3 rectifies itself (its poses are then those of its rectified left camera, R1 away from
    the real one). ``Stereo.T_c1_c2`` is camera 2's pose in camera 1, the inverse of rovlib's
    x_r = R x_l + T. Integers where ORB-SLAM3 reads integers (it exits otherwise)."""
    width, height = (int(v) for v in calibration.image_size)
    if not rectified:
        require_pinhole(calibration, "ORB-SLAM3 settings for the raw cameras")
    if rectified:
        K1, K2, T = rectified_rig(calibration)
        R, D1, D2 = np.eye(3), None, None
    else:
        K1, K2, R, T = calibration.K1, calibration.K2, calibration.R, calibration.T.ravel()
        D1, D2 = calibration.D1.ravel(), calibration.D2.ravel()
    T_c1_c2 = np.linalg.inv(np.block([[R, T.reshape(3, 1)], [np.zeros((1, 3)), np.ones((1, 1))]]))
    lines = ["%YAML:1.0", "", 'File.version: "1.0"', "", 'Camera.type: "PinHole"']
    for name, K, D in (("Camera1", K1, D1), ("Camera2", K2, D2)):
        lines += [f"{name}.fx: {K[0, 0]:.9f}", f"{name}.fy: {K[1, 1]:.9f}",
                  f"{name}.cx: {K[0, 2]:.9f}", f"{name}.cy: {K[1, 2]:.9f}"]
        if D is not None:
            D = np.concatenate([D, np.zeros(max(0, 5 - len(D)))])
            lines += [f"{name}.{key}: {value:.9f}"
                      for key, value in zip(("k1", "k2", "p1", "p2", "k3"), D[:5])]
    data = ", ".join(f"{v:.12g}" for v in T_c1_c2.ravel())
    lines += ["", f"Camera.width: {width}", f"Camera.height: {height}",
              f"Camera.fps: {max(1, int(round(require_positive('rate_hz', rate_hz))))}",
              "Camera.RGB: 0", "",
              "Stereo.ThDepth: " + f"{THRESHOLD_DEPTH_BASELINES:.1f}",
              "Stereo.T_c1_c2: !!opencv-matrix", "  rows: 4", "  cols: 4", "  dt: f",
              f"  data: [{data}]", ""]
    lines += [f"ORBextractor.{key}: {_yaml_number(value)}" for key, value in ORB_EXTRACTOR.items()]
    lines += [""] + [f"Viewer.{key}: {_yaml_number(value)}" for key, value in VIEWER.items()]
    lines += ["", "# the simulated seabed repeats every 1.584 m: ORB-SLAM3 closes false loops on it",
              f"loopClosing: {int(bool(loop_closing))}", ""]
    return "\n".join(lines)


def _yaml_number(value) -> str:
    return str(value) if isinstance(value, int) else f"{float(value):.6f}"


def write_settings(calibration: StereoCalibration, path: str | os.PathLike, **options) -> Path:
    path = Path(path)
    path.write_text(settings_text(calibration, **options))
    return path


def frames_per_loop(rate_hz: float, camera_rate_hz: float) -> int:
    """Camera frames per loop: ``camera_rate_hz`` / ``rate_hz``, which must be a whole number."""
    ratio = camera_rate_hz / rate_hz
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise RovlibError(f"the peer's camera rate {camera_rate_hz:g} Hz must be a whole multiple "
                          f"of the loop's {rate_hz:g} Hz")
    return int(round(ratio))


def twist_between(pose_cw_first: np.ndarray, pose_cw_second: np.ndarray, dt: float) -> np.ndarray:
    """(u, v, w, p, q, r) of the camera from the first pose to the second, in its own frame at
    the first (``rovlib.core.kinematics.interval_twist``, the convention of ``truth.csv``); poses are
    given world-to-camera, as ORB-SLAM3 gives them."""
    R0, R1 = pose_cw_first[:3, :3].T, pose_cw_second[:3, :3].T
    return kinematics.interval_twist(R0, -R0 @ pose_cw_first[:3, 3], R1, -R1 @ pose_cw_second[:3, 3],
                                     dt)


@dataclass
class PeerFrame:
    """What the peer said about one frame (``reply`` is its JSON, or None when it said nothing)."""

    t: float
    state: str
    reply: dict | None
    wall_ms: float  # the client's wall time for the round trip (rectification excluded)
    cpu_ms: float  # the peer's CPU time (all threads) spent since the previous frame


class PeerError(Exception):
    """The peer process failed (exited, crashed, timed out, protocol broken)."""


class OrbSlam3Stereo:
    """ORB-SLAM3 stereo as a rovlib vision method: ``process(left, right)`` per pair in time
    order gives an ``Estimate`` (see the module docstring); ``close()`` or a ``with`` block ends
    the peer process.

    ``vocabulary``: a DBoW2 text file (``vocabulary()``); ``workdir``: where the settings and the
    peer's log go (if None, a temporary folder, removed on close unless the peer failed).
    ``camera_rate_hz``: the rate of the frames the peer sees, an integer multiple of the loop's
    ``rate_hz`` (default the same): the frames between two loops go to ``track_between`` and the
    estimate of ``process`` spans the loop's interval (the monocular modes need it: at the
    paper's 5 frames/s they do not initialise, ``rovlib.methods.orbslam3_mono``).

    Subclasses change the mode through four hooks: ``MODE`` and ``_settings`` (what ORB-SLAM3
    runs), ``_images`` (what it is fed), ``_extra`` (the IMU samples) and ``_scale`` (the
    metric scale of its map, and the distance from the bottom)."""

    MODE = "stereo"
    timestamps = True  # the loop passes each frame's own time to ``process`` (``rovlib.live.loop``)

    def __init__(self, calibration: StereoCalibration, vocabulary: str | os.PathLike,
                 rate_hz: float = config.FRAME_RATE_HZ, workdir: str | os.PathLike | None = None,
                 timeout_s: float = 10.0, init_timeout_s: float = 300.0,
                 camera_rate_hz: float | None = None):
        python = _require_peer()  # before any folder or file is made
        self.calibration = calibration
        self.rate_hz = require_positive("rate_hz", rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.camera_rate_hz = self.rate_hz if camera_rate_hz is None else \
            require_positive("camera_rate_hz", camera_rate_hz)
        self.frames_per_loop = frames_per_loop(self.rate_hz, self.camera_rate_hz)
        self.timeout_s = require_positive("timeout_s", timeout_s)
        self.rectifier = calibration.rectifier()
        self.R1 = np.asarray(calibration.R1, float)
        self._own_workdir = workdir is None  # removed on a clean close, kept after a failure
        self.workdir = Path(workdir or tempfile.mkdtemp(prefix="rovlib-orbslam3-")).resolve()
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.settings_path = self.workdir / f"orbslam3_{self.MODE}.yaml"
        self.settings_path.write_text(self._settings())
        self.log_path = self.workdir / "peer.log"
        self.failure = ""  # why the peer is gone, once it is
        self.frames: list[PeerFrame] = []
        self.load_s = float("nan")
        self._t = None  # the last frame's timestamp (s)
        self._last_pose = None  # at the last loop frame
        self._broken = False  # a frame since the last loop frame was not tracked, or the map moved
        # frames tracked since the loop's last: their wall time, the peer's CPU and this
        # process's (rectification, the pipe), all of them the next loop's work
        self._between_ms = self._between_cpu_ms = self._between_own_cpu_ms = 0.0
        self._last_cpu_s = 0.0
        self._log = open(self.log_path, "ab")
        self._process = subprocess.Popen(
            [str(python), "-u", str(SERVER)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=self._log, cwd=str(self.workdir))
        axis = self.R1 @ np.array([0.0, 0.0, 1.0])  # the real left optical axis, rectified coords
        reply = self._request({"op": "init", "mode": self.MODE,
                               "vocabulary": str(Path(vocabulary).resolve()),
                               "settings": str(self.settings_path), "axis": axis.tolist()},
                              timeout_s=init_timeout_s)
        if reply is None or not reply.get("ok"):
            why = self.failure or (reply or {}).get("error", "no reply")
            self.failure = f"did not start: {why}"  # keeps the work folder and its log
            self.close()
            raise RovlibError(f"ORB-SLAM3 peer did not start: {why} (log: {self.log_path})")
        self.load_s = float(reply["load_s"])
        self._last_cpu_s = float(reply["cpu_s"])

    # -- the mode's hooks ----------------------------------------------------------------------

    def _settings(self) -> str:
        return settings_text(self.calibration, rate_hz=self.camera_rate_hz)

    def _images(self, rect_left: np.ndarray, rect_right: np.ndarray) -> list[np.ndarray]:
        return [rect_left, rect_right]

    def _extra(self, t: float) -> dict:
        """More of the track request (the IMU samples up to ``t``)."""
        return {}

    def _scale(self, rect_left: np.ndarray, reply: dict, tracked: bool):
        """(metres per map unit or None when unknown, distance from the bottom (m), its validity,
        why not): stereo maps are metric; the distance is where the left optical axis meets the
        plane fitted to the tracked map points, the fit rovlib's own methods use
        (``rovlib.vision.pipeline.bottom_distance``), so that both are scored alike."""
        points = np.asarray(reply.get("points_c") or [], float).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)] @ np.asarray(self.R1, float)
        distance, _, ok = bottom_distance(points) if tracked else (0.0, 0.0, False)
        return 1.0, float(distance), bool(ok), "" if ok else "no plane of tracked map points"
    # -- the pipe -----------------------------------------------------------------------------

    def _request(self, header: dict, payload: bytes = b"", timeout_s: float | None = None):
        """Send one request and wait for its reply line; None (and ``failure`` set, the process
        killed) when the peer is gone or silent for ``timeout_s``. Writing and reading both run in
        a helper thread: a stopped peer blocks the write of a frame (larger than the pipe's
        buffer) as well as the read, and the timeout covers both."""
        if self.failure:
            return None
        process = self._process
        if process.poll() is not None:
            self._fail(f"peer exited with status {process.returncode}")
            return None
        timeout_s = timeout_s or self.timeout_s
        box = {}

        def exchange():
            try:
                process.stdin.write(json.dumps(header).encode() + b"\n" + payload)
                process.stdin.flush()
                box["line"] = process.stdout.readline()
            except (OSError, ValueError) as error:  # broken pipe: the peer is gone
                box["error"] = error

        worker = threading.Thread(target=exchange, daemon=True)
        worker.start()
        worker.join(timeout_s)
        if worker.is_alive():
            self._fail(f"peer did not answer within {timeout_s:g} s")  # the kill frees the thread
            worker.join(5)
            return None
        line = box.get("line", b"")
        if not line:
            status = self._wait_status()
            self._fail(f"peer exited with status {status}" + (
                f" (killed by signal {-status})" if status is not None and status < 0 else ""))
            return None
        try:
            return json.loads(line)
        except json.JSONDecodeError:
            self._fail(f"peer broke the protocol: {line[:80]!r}")
            return None

    def _wait_status(self):
        try:
            return self._process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return None

    def _fail(self, why: str) -> None:
        self.failure = why
        self._kill()

    def _kill(self) -> None:
        process = self._process
        if process.poll() is None:
            process.kill()
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass

    # -- frames -------------------------------------------------------------------------------

    def _track(self, left: np.ndarray, right: np.ndarray | None, t: float):
        """Feed one frame to the peer: (reply or None, rectified left image, timings)."""
        start = time.perf_counter()
        grey_left = _grey(left)
        rect_left, rect_right = self.rectifier.rectify(grey_left, _grey(right)) \
            if right is not None and self.MODE == "stereo" else \
            (self.rectifier.rectify_left(grey_left), None)
        rectified_at = time.perf_counter()
        images = self._images(rect_left, rect_right)
        height, width = rect_left.shape
        reply = self._request({"op": "track", "t": t, "width": width, "height": height,
                               "images": len(images), **self._extra(t)},
                              b"".join(np.ascontiguousarray(image).tobytes() for image in images))
        done = time.perf_counter()
        timings = {"rectify": (rectified_at - start) * 1e3, "peer": (done - rectified_at) * 1e3}
        cpu_ms = float("nan")
        if reply is not None and "cpu_s" in reply:
            cpu_ms = (float(reply["cpu_s"]) - self._last_cpu_s) * 1e3
            self._last_cpu_s = float(reply["cpu_s"])
        state = "PEER_FAILED" if reply is None else reply.get("state", "ERROR")
        self.frames.append(PeerFrame(t, state, reply, timings["peer"], cpu_ms))
        timings["total"] = (done - start) * 1e3
        timings["peer_cpu"] = cpu_ms  # the peer's CPU (all its threads) for this frame; NaN if gone
        self._t = t
        return reply, rect_left, timings

    def _next_time(self, t: float | None) -> float:
        t = (0.0 if self._t is None else self._t + self.dt / self.frames_per_loop) \
            if t is None else float(t)
        if self._t is not None and t <= self._t:  # ORB-SLAM3 needs increasing timestamps
            raise RovlibError(f"frame time {t:g} s is not after the previous frame's "
                              f"{self._t:g} s")
        return t

    @staticmethod
    def _pose(reply: dict | None):
        """The tracked 4x4 world-to-camera pose of a reply, or None."""
        if reply is None or not reply.get("ok") or reply.get("state") not in TRACKING_STATES:
            return None
        pose = reply.get("pose_cw")
        if pose is None:
            return None
        pose = np.array(pose, float).reshape(4, 4)
        return pose if np.all(np.isfinite(pose)) else None

    def track_between(self, left: np.ndarray, right: np.ndarray | None = None,
                      t: float | None = None) -> None:
        """A frame between two loop frames (``camera_rate_hz`` above the loop's rate): tracked,
        no estimate. A frame lost, or a map change, breaks the loop's interval."""
        start_cpu = time.process_time()
        reply, _, timings = self._track(left, right, self._next_time(t))
        self._between_own_cpu_ms += (time.process_time() - start_cpu) * 1e3
        self._between_ms += timings["total"]
        self._between_cpu_ms += timings["peer_cpu"]
        if self._pose(reply) is None or (reply or {}).get("map_changed"):
            self._broken = True

    def process(self, left: np.ndarray, right: np.ndarray | None = None,
                t: float | None = None) -> Estimate:
        """The estimate of this frame against the previous loop frame (see the module
        docstring). ``t`` (s) defaults to the last frame's plus one camera period; the twist is
        over ``dt``, which a caller may set per frame as ``rovlib.live.loop`` does for the pipeline
        (the time actually elapsed)."""
        reply, rect_left, timings = self._track(left, right, self._next_time(t))
        # the frames between loops are the loop's work too (Table 6): their time is added
        timings["between"] = self._between_ms
        timings["peer"] += self._between_ms
        timings["peer_cpu"] += self._between_cpu_ms
        timings["between_cpu"] = self._between_own_cpu_ms  # this process's, outside the loop's call
        self._between_ms = self._between_cpu_ms = self._between_own_cpu_ms = 0.0
        broken, self._broken = self._broken, False
        previous, pose = self._last_pose, self._pose(reply)
        self._last_pose = pose
        if reply is None:
            return _invalid(f"ORB-SLAM3 peer failed: {self.failure}", timings)
        if not reply.get("ok"):
            return _invalid(f"ORB-SLAM3 peer error: {reply.get('error', '?')}", timings)
        n_tracked = int(reply.get("n_tracked", 0))
        state = reply.get("state", "ERROR")
        if pose is None:
            return _invalid(f"ORB-SLAM3 {state.lower().replace('_', ' ')}", timings, n_tracked)
        scale, distance, distance_valid, scale_reason = self._scale(rect_left, reply, True)
        if not distance_valid:
            distance = 0.0
        why = "no pose at the previous frame" if previous is None else \
            "the map changed since the previous frame" if reply.get("map_changed") else \
            "tracking was lost between the loop's frames" if broken else \
            scale_reason if scale is None else ""
        if why:
            return Estimate(np.zeros(6), False, f"ORB-SLAM3: {why}", 0, 0, n_tracked, n_tracked,
                            distance, distance, distance_valid, timings)
        rectified = twist_between(previous, pose, self.dt)
        twist = np.concatenate([scale * self.R1.T @ rectified[:3], self.R1.T @ rectified[3:]])
        if not np.all(np.isfinite(twist)):
            return _invalid("ORB-SLAM3: non-finite twist", timings, n_tracked)
        return Estimate(twist, True, "ok", 0, 0, n_tracked, n_tracked, distance, distance,
                        distance_valid, timings)

    def reset(self) -> None:
        """Forget the previous frame (ORB-SLAM3 keeps its map)."""
        self._last_pose = None
        self._broken = False

    def lost_frames(self) -> int:
        return sum(1 for frame in self.frames if frame.state not in TRACKING_STATES)

    def report(self) -> dict:
        """What a run log's summary says of the peer: its failure ("" if none), the frames it did
        not track, its load time (s), and its wall and CPU time per frame (medians, ms)."""
        cpu = [f.cpu_ms for f in self.frames if np.isfinite(f.cpu_ms)]
        return {"peer_failure": self.failure, "peer_frames": len(self.frames),
                "peer_lost_frames": self.lost_frames(), "peer_load_s": self.load_s,
                "peer_wall_ms_median": float(np.median([f.wall_ms for f in self.frames]))
                if self.frames else float("nan"),
                "peer_cpu_ms_median": float(np.median(cpu)) if cpu else float("nan")}

    def close(self) -> None:
        """Shut the peer down (killed if it does not within 10 s); idempotent."""
        if getattr(self, "_process", None) is None:
            return
        if not self.failure and self._process.poll() is None:
            self._request({"op": "shutdown"}, timeout_s=10.0)
        try:
            self._process.stdin.close()
        except OSError:
            pass
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._kill()
        self._process.stdout.close()
        self._log.close()
        self._process = None
        if self._own_workdir and not self.failure:
            shutil.rmtree(self.workdir, ignore_errors=True)

    def __enter__(self) -> "OrbSlam3Stereo":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _grey(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _invalid(reason: str, timings: dict, n_tracked: int = 0) -> Estimate:
    return Estimate(np.zeros(6), False, reason, 0, 0, n_tracked, 0, 0.0, 0.0, False, timings)
