"""ORB-SLAM3 as a peer process: requests on stdin, replies on stdout (GPL-3.0, see LICENSE).

Run by the peer's own interpreter (``.venv-peers/bin/python peers/orbslam3/server.py``); rovlib's
client (``rovlib.methods.orbslam3``) starts it and is the only one that needs to know the protocol, which
README.md in this folder documents. In short: every request is one line of JSON (a header),
followed, for ``track``, by the raw image bytes it announces; every reply is one line of JSON.

    {"op": "init", "mode": "stereo", "vocabulary": PATH, "settings": PATH, "axis": [0, 0, 1]}
    {"op": "track", "t": SECONDS, "width": W, "height": H, "images": 2 | 1[, "imu": [[t, gx, ...]]]}
        + W*H bytes of the left image, W*H of the right (grey uint8, row-major); the monocular
        modes send the left image only, and ``imu_monocular`` the IMU samples since the last frame
    {"op": "shutdown"}

Replies carry ``ok`` (false with ``error`` when the request failed; the process stays up unless
ORB-SLAM3 itself exits) and, for ``track``: ``t``, ``state`` (ORB-SLAM3's tracking state by name),
``pose_cw`` (the camera's 4x4 world-to-camera pose, row-major, or null when ORB-SLAM3 has none),
``n_tracked`` (map points tracked in this frame), ``median_depth_m`` (the median, over those map
points, of their depth along ``axis`` in the camera frame; null without points), ``points_c``
(those map points in the camera frame, N x 3 in metres of the map, to 10 µm; null without),
``map_changed``
(a loop closure, map merge or global bundle adjustment since the last reply: the world frame may
have moved), ``imu_initialized`` (ORB-SLAM3's inertial initialisation is done: from then on a
monocular-inertial map has metric scale), ``track_ms`` (wall time of the track call) and ``cpu_s`` (this process's CPU time so
far, all threads).

ORB-SLAM3 writes its log to stdout (C++ ``std::cout``). So that it cannot corrupt the protocol,
the protocol gets a private copy of the original stdout and file descriptor 1 is pointed at
stderr before ORB-SLAM3 is loaded.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

MODES = {"stereo": "STEREO", "monocular": "MONOCULAR", "imu_monocular": "IMU_MONOCULAR"}
IMAGES = {"stereo": 2, "monocular": 1, "imu_monocular": 1}


def _protocol_streams():
    """(requests, replies): binary stdin, and a private duplicate of stdout; fd 1 -> stderr."""
    replies = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return sys.stdin.buffer, replies


def _read_exact(stream, size: int) -> bytes:
    chunks, remaining = [], size
    while remaining:
        chunk = stream.read(remaining)
        if not chunk:
            raise EOFError(f"stdin closed with {remaining} of {size} image bytes missing")
        chunks.append(chunk)
        remaining -= len(chunk)
    return b"".join(chunks)


class Peer:
    def __init__(self):
        self.slam = None
        self.mode = None
        self.axis = np.array([0.0, 0.0, 1.0])

    def init(self, request: dict) -> dict:
        import pyorbslam3

        mode = request.get("mode", "stereo")
        if mode not in MODES:
            return {"ok": False, "error": f"unknown mode {mode!r}; known: {', '.join(MODES)}"}
        axis = np.asarray(request.get("axis", [0.0, 0.0, 1.0]), float)
        self.axis = axis / np.linalg.norm(axis)
        start = time.perf_counter()
        self.slam = pyorbslam3.Slam(request["vocabulary"], request["settings"],
                                    getattr(pyorbslam3.Sensor, MODES[mode]), use_viewer=False)
        self.mode = mode
        return {"ok": True, "mode": mode, "load_s": time.perf_counter() - start,
                "cpu_s": time.process_time()}

    def track(self, request: dict, images: list[np.ndarray]) -> dict:
        start = time.perf_counter()
        t = float(request["t"])
        imu = request.get("imu")
        if self.mode == "imu_monocular":
            if imu is None:
                return {"ok": False, "error": "imu_monocular needs the IMU samples since the "
                                              "previous frame with every frame"}
            imu = np.asarray(imu, float).reshape(-1, 7)
        elif imu:
            return {"ok": False, "error": f"{self.mode} takes no IMU samples"}
        if self.mode == "stereo":
            result = self.slam.track_stereo(images[0], images[1], t)
        elif self.mode == "monocular":
            result = self.slam.track_monocular(images[0], t)
        else:
            result = self.slam.track_monocular(images[0], t, imu=imu)
        track_ms = (time.perf_counter() - start) * 1e3
        pose = result.pose_cw if result.pose_valid else None
        depth, in_camera = None, None
        if pose is not None and result.num_tracked_points > 0:
            points = np.asarray(self.slam.tracked_map_points(), float).reshape(-1, 3)
            if len(points):
                camera = points @ pose[:3, :3].T + pose[:3, 3]
                depth = float(np.median(camera @ self.axis))
                in_camera = np.round(camera, 5).tolist()
        return {"ok": True, "t": t, "state": result.state.name,
                "pose_cw": None if pose is None else np.asarray(pose, float).ravel().tolist(),
                "n_tracked": int(result.num_tracked_points), "median_depth_m": depth,
                "points_c": in_camera,
                "map_changed": bool(self.slam.map_changed()),
                "imu_initialized": bool(self.slam.imu_initialized()),
                "imu_init_s": float(self.slam.time_from_imu_init()) if self.slam.inertial else 0.0,
                "track_ms": track_ms, "cpu_s": time.process_time()}

    def shutdown(self) -> dict:
        if self.slam is not None:
            self.slam.shutdown()
            self.slam = None
        return {"ok": True, "cpu_s": time.process_time()}


def serve(requests, replies) -> int:
    peer = Peer()

    def reply(message: dict) -> None:
        replies.write(json.dumps(message).encode() + b"\n")

    while True:
        line = requests.readline()
        if not line:
            peer.shutdown()
            return 0
        try:
            request = json.loads(line)
            op = request.get("op")
            if op == "track":
                width, height = int(request["width"]), int(request["height"])
                count = IMAGES.get(peer.mode or "stereo", 2)
                images = [np.frombuffer(_read_exact(requests, width * height), np.uint8)
                          .reshape(height, width) for _ in range(int(request.get("images", count)))]
                if peer.slam is None:
                    reply({"ok": False, "error": "track before init"})
                elif len(images) != count:
                    reply({"ok": False, "error": f"{peer.mode} takes {count} images a frame"})
                else:
                    reply(peer.track(request, images))
            elif op == "init":
                reply(peer.init(request))
            elif op == "shutdown":
                reply(peer.shutdown())
                return 0
            else:
                reply({"ok": False, "error": f"unknown op {op!r}"})
        except EOFError as error:
            print(f"peer: {error}", file=sys.stderr)
            peer.shutdown()
            return 1
        except Exception as error:  # the reply names it; the client decides what it means
            reply({"ok": False, "error": f"{type(error).__name__}: {error}"})


if __name__ == "__main__":
    sys.exit(serve(*_protocol_streams()))
