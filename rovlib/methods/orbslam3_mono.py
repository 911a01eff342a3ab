"""The real ORB-SLAM3 monocular, scaled two ways: the paper's "SLAM lasers" and "SLAM IMU" (MIT client).

The paper compares its stereo method with ORB-SLAM set-ups (§3, Tables 2–6): "SLAM lasers" (a
single camera, its scale from two laser dots, eq. 1) and "SLAM IMU" (a single camera and an
inertial unit). These are those two with the real ORB-SLAM3 1.0 (Campos et al., IEEE T-RO 37(6),
2021) as the peer process of ``rovlib.methods.orbslam3`` (same pipe, same vocabulary, loop closing off):

* ``OrbSlam3MonoLaser``: ORB-SLAM3 ``MONOCULAR``. Its map has an arbitrary scale; the two laser
  dots give the metric distance D along the left optical axis (eq. 1, found as the laser analogue
  finds them, ``rovlib.methods.laser_mono``), and the median depth of the tracked map points
  along the same axis gives it in map units, d. Metres per map unit s = D / d, the median over the
  last ``SCALE_WINDOW`` loop frames (the map's scale drifts slowly; one frame's d is noisy), scales
  the twist's translation; the distance from the bottom is D where the dots are found, s·d where
  not. The dots move with the camera: they are inpainted (Telea, ``cv2.inpaint``) before the image
  goes to ORB-SLAM3, so that no map point sits on them.
* ``OrbSlam3MonoImu``: ORB-SLAM3 ``IMU_MONOCULAR``, fed every accelerometer and gyro sample
  (``rovlib.core.measurements.InertialSample``: body axes, specific force) with the frame it precedes,
  the IMU's datasheet noise (``rovlib.estimation.imu_noise``: densities, random walks, rate) and the
  camera's pose on the body (``IMU.T_b_c1``: the rectified left camera, R_bc R1ᵀ, at the mount's
  lever arm). Its map is metric once ORB-SLAM3's inertial
  initialisation is done (``imu_initialized``); before that every estimate is invalid.

Both see their frames at ``camera_rate_hz`` (``rovlib.methods.orbslam3``): measured on rendered
``constant-surge`` flights, ORB-SLAM3 monocular never initialised at the paper's 5 frames/s
(0.1 m/s, 25 s: no frame tracked; with 3000 features and a FAST threshold of 12 it initialised at
5.6 s and was lost again), initialised at 10 frames/s at 0.1 m/s but lost the map at 0.2 m/s, and
at 20 frames/s initialised after 4–6 s and tracked to the end at both speeds. So they run at 20
frames/s while the control loop stays at 5 Hz (``rovlib.live.loop``: the frames between two loops are
tracked, the estimate spans the loop's interval). Monocular SLAM also initialises only while the
camera moves, which the loop's safe state (no surge without valid vision) would never allow: the
loop flies an initialisation phase first (``rovlib.live.loop.INITIALISATION``).
"""

from __future__ import annotations

import cv2
import numpy as np

from rovlib.core import config
from rovlib.estimation.imu_noise import ImuNoise  # the unit's datasheet noise (kept importable from here)
from rovlib.core.measurements import InertialSample
from rovlib.methods.orbslam3 import OrbSlam3Stereo, settings_text
from rovlib.calibration.rig import Lasers, Mount

MONO_CAMERA_RATE_HZ = 20.0  # frames/s the monocular peers need (module docstring)
SCALE_WINDOW = 5  # loop frames (1 s at 5 Hz) in the median of the laser scale
INPAINT_RADIUS_PX = 3
LASER_MASK_FACTOR = 2.0  # inpainted disc radius, in dot radii, plus the margin below
LASER_MASK_MARGIN_PX = 4
# ORB-SLAM3 refines a monocular-inertial map's scale by visual-inertial bundle adjustments 5 and
# 15 s after its inertial initialisation (Campos et al. 2021, § V; LocalMapping.cc): its scale is
# trusted from then on
IMU_SETTLE_S = 15.0


class OrbSlam3MonoLaser(OrbSlam3Stereo):
    """ORB-SLAM3 monocular scaled by two laser dots (module docstring); ``right`` images are
    ignored. ``tilt_rad`` and ``separation_m`` as for ``rovlib.methods.laser_mono``."""

    MODE = "monocular"
    needs_initialisation = True  # moves before it tracks (rovlib.live.loop.Initialisation)

    def __init__(self, calibration, vocabulary, rate_hz: float = config.FRAME_RATE_HZ,
                 camera_rate_hz: float = MONO_CAMERA_RATE_HZ, tilt_rad: float = 0.0,
                 separation_m: float = Lasers().separation_m, **options):
        from rovlib.methods.laser_mono import LaserMonoOdometry

        # the laser analogue's dot finder (eq. 1), on the same rectified left image
        self.finder = LaserMonoOdometry(calibration, rate_hz=rate_hz, tilt_rad=tilt_rad,
                                        separation_m=separation_m)
        self._scales: list[float] = []
        self._dots = None
        super().__init__(calibration, vocabulary, rate_hz, camera_rate_hz=camera_rate_hz,
                         **options)

    def _images(self, rect_left, rect_right):
        self._dots = dots = self.finder.find_dots(rect_left)
        if not len(dots.pixels):
            return [rect_left]
        mask = np.zeros(rect_left.shape, np.uint8)
        for (u, v), radius in zip(dots.pixels, dots.radii_px):
            cv2.circle(mask, (int(round(u)), int(round(v))),
                       int(np.ceil(LASER_MASK_FACTOR * radius)) + LASER_MASK_MARGIN_PX, 255, -1)
        return [cv2.inpaint(rect_left, mask, INPAINT_RADIUS_PX, cv2.INPAINT_TELEA)]

    def _scale(self, rect_left, reply, tracked):
        dots = self._dots
        depth = reply.get("median_depth_m")
        mapped = tracked and depth is not None and np.isfinite(depth) and depth > 0
        if mapped and dots is not None and dots.ok:
            self._scales = (self._scales + [dots.distance_m / depth])[-SCALE_WINDOW:]
        if not self._scales:
            why = dots.reason if dots is not None and not dots.ok else "no tracked map points"
            return None, 0.0, False, f"no scale yet ({why})"
        scale = float(np.median(self._scales))
        if dots is not None and dots.ok:
            return scale, float(dots.distance_m), True, ""
        return (scale, scale * float(depth), True, "") if mapped else \
            (scale, 0.0, False, "no tracked map points")

    def reset(self) -> None:
        super().reset()
        self._scales = []  # a new map after a loss has a new scale


def imu_settings_text(imu: ImuNoise, T_b_c1: np.ndarray) -> str:
    """The ``IMU.*`` block of ORB-SLAM3 1.0 settings (``T_b_c1``: camera 1's pose in the IMU's
    frame, 4x4)."""
    data = ", ".join(f"{v:.12g}" for v in np.asarray(T_b_c1, float).ravel())
    return "\n".join([
        "IMU.T_b_c1: !!opencv-matrix", "  rows: 4", "  cols: 4", "  dt: f", f"  data: [{data}]",
        "IMU.InsertKFsWhenLost: 0",
        f"IMU.NoiseGyro: {imu.gyro_noise_density:.9g}",
        f"IMU.NoiseAcc: {imu.accel_noise_density:.9g}",
        f"IMU.GyroWalk: {imu.gyro_bias_walk:.9g}",
        f"IMU.AccWalk: {imu.accel_bias_walk:.9g}",
        f"IMU.Frequency: {float(imu.rate_hz):.6f}", ""])


class OrbSlam3MonoImu(OrbSlam3Stereo):
    """ORB-SLAM3 monocular-inertial (module docstring): feed every ``InertialSample`` to
    ``observe`` before the frame it precedes; ``mount`` is the left camera's on the body."""

    MODE = "imu_monocular"
    needs_initialisation = True

    def __init__(self, calibration, vocabulary, imu: ImuNoise,
                 rate_hz: float = config.FRAME_RATE_HZ,
                 camera_rate_hz: float = MONO_CAMERA_RATE_HZ, mount: Mount = Mount(),
                 **options):
        self.imu = imu
        self.mount = mount
        self._samples: list[list[float]] = []
        super().__init__(calibration, vocabulary, rate_hz, camera_rate_hz=camera_rate_hz,
                         **options)

    def camera_in_body(self) -> np.ndarray:
        """T_b_c1: the rectified left camera (the one ORB-SLAM3 sees) in the body frame."""
        T = np.eye(4)
        T[:3, :3] = self.mount.rotation @ np.asarray(self.calibration.R1, float).T
        T[:3, 3] = self.mount.position
        return T

    def _settings(self) -> str:
        return settings_text(self.calibration, rate_hz=self.camera_rate_hz) + \
            imu_settings_text(self.imu, self.camera_in_body())

    def observe(self, sample) -> None:
        """Keep an inertial sample for the next frame (other samples carry nothing it uses)."""
        if isinstance(sample, InertialSample):
            values = [sample.time, *sample.angular_rate, *sample.specific_force]
            if np.all(np.isfinite(values)):
                self._samples.append([float(v) for v in values])

    def _images(self, rect_left, rect_right):
        return [rect_left]

    def _extra(self, t: float) -> dict:
        # the samples in (previous frame, t]; later ones wait for the next frame
        now = [s for s in self._samples if s[0] <= t + 1e-9]
        self._samples = self._samples[len(now):]
        return {"imu": now}

    def _scale(self, rect_left, reply, tracked):
        scale, distance, ok, why = super()._scale(rect_left, reply, tracked)
        since = reply.get("imu_init_s") or 0.0
        if not reply.get("imu_initialized") or since < IMU_SETTLE_S:
            return None, 0.0, False, f"IMU initialised {since:.0f} s ago, not yet " \
                                     f"{IMU_SETTLE_S:g} s (the map's scale is not refined)"
        return scale, distance, ok, why


__all__ = ["ImuNoise", "MONO_CAMERA_RATE_HZ", "OrbSlam3MonoImu", "OrbSlam3MonoLaser",
           "imu_settings_text"]
