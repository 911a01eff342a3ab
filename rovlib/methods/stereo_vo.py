"""Keyframe stereo visual odometry: the analogue of the paper's "SLAM stereo" (ORB-SLAM2 in stereo
mode; Mur-Artal & Tardós, IEEE T-RO 33(5), 2017), without loop closure or bundle adjustment.

Map points are triangulated once per keyframe (the same rectification, ORB and row block matching
as the stereo method's descriptor front end, ``rovlib.vision.pipeline.DESCRIPTOR``, the default here; the
tracking front end keeps no descriptors and is refused). Every frame's ORB features are matched to
the keyframe's and its pose relative to the keyframe is found by PnP with RANSAC (``cv2.solvePnPRansac``
on normalised rectified coordinates, refined by Levenberg–Marquardt on the inliers; Lepetit et al.,
"EPnP", IJCV 2009). The speed is the difference of consecutive poses over the frame interval — the
camera's mean twist, the same quantity as the stereo method's. A new keyframe is taken when fewer
than ``rekey_inliers`` map points are still seen; a frame whose pose fails starts a new keyframe.

Unlike the paper's method, the velocity does not come from the image motion of one frame pair but
from poses against a keyframe that may be several frames old; the distance from the bottom is the
same plane fit on the current frame's stereo points.
"""

from __future__ import annotations

import cv2
import numpy as np

from rovlib.core import config
from rovlib.core.errors import RovlibError
from rovlib.vision.pipeline import DESCRIPTOR, PipelineConfig, VisionPipeline

MIN_POINTS = 12
REKEY_INLIERS = 120
REPROJECTION_PX = 2.0


class StereoOdometry(VisionPipeline):
    """``process(left, right)`` -> ``Estimate``, as ``VisionPipeline``, by keyframe PnP."""

    def __init__(self, calibration, settings: PipelineConfig = DESCRIPTOR,
                 rate_hz: float = config.FRAME_RATE_HZ, rekey_inliers: int = REKEY_INLIERS):
        if settings.tracker != "descriptor":  # keyframe matching needs every frame's descriptors
            raise RovlibError(f"stereo VO needs the descriptor tracker, got {settings.tracker!r} "
                              f"(use pipeline.DESCRIPTOR)")
        super().__init__(calibration, settings, rate_hz)
        self.rekey_inliers = int(rekey_inliers)
        self._keyframe = None
        self._last_pose = (np.eye(3), np.zeros(3))

    def reset(self) -> None:
        super().reset()
        self._keyframe = None
        self._last_pose = (np.eye(3), np.zeros(3))

    def _start_keyframe(self, frame):
        self._keyframe = frame
        self._last_pose = (np.eye(3), np.zeros(3))

    def _motion(self, previous, frame, lap):
        if previous is None or self._keyframe is None:
            self._start_keyframe(frame)
            return np.zeros(6), False, "first frame", 0, 0
        keyframe = self._keyframe
        pairs = self._track(keyframe, frame)
        lap("track")
        if len(pairs):
            pairs = pairs[np.isfinite(keyframe.xyz[pairs[:, 0]]).all(axis=1)]
        if len(pairs) < MIN_POINTS:
            self._start_keyframe(frame)
            return np.zeros(6), False, f"{len(pairs)} map points seen, {MIN_POINTS} needed", \
                len(pairs), 0
        objects = keyframe.xyz[pairs[:, 0]].astype(np.float64)
        images = frame.normalised[pairs[:, 1]].astype(np.float64)
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            objects, images, np.eye(3), None, iterationsCount=100,
            reprojectionError=REPROJECTION_PX / self.f, confidence=0.999,
            flags=cv2.SOLVEPNP_EPNP)
        if not found or inliers is None or len(inliers) < MIN_POINTS:
            self._start_keyframe(frame)
            return np.zeros(6), False, "no PnP consensus", len(pairs), 0
        inliers = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(objects[inliers], images[inliers], np.eye(3), None,
                                          rvec, tvec)
        R_cur, t_cur = cv2.Rodrigues(rvec)[0], tvec.ravel()  # X_cur = R X_key + t
        R_prev, t_prev = self._last_pose
        R = R_cur @ R_prev.T  # previous -> current frame, for points
        t = t_cur - R @ t_prev
        centre = -R.T @ t  # the current camera's centre in the previous frame
        omega = cv2.Rodrigues(R.T)[0].ravel()  # the camera's own rotation, previous -> current
        twist = np.concatenate([centre, omega]) / self.dt
        if len(inliers) < self.rekey_inliers:
            self._start_keyframe(frame)
        else:
            self._last_pose = (R_cur, t_cur)
        return twist, True, "ok", len(pairs), len(inliers)
