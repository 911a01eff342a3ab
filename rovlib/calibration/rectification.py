"""Stereo calibration, rectification maps and the calibration file (paper §2.1, §2.3.1–2.3.2).

The paper undistorts with Brown's model and calibrates with Zhang's method as OpenCV implements them.
Its eqs. (2)–(5) write the same model as OpenCV's, in a different notation: OpenCV's normalised
coordinates x' = X/Z, y' = Y/Z, r^2 = x'^2 + y'^2 are distorted to

    x'' = x' (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x'y' + p2 (r^2 + 2 x'^2)
    y'' = y' (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y'^2) + 2 p2 x'y'

and mapped to pixels u = fx x'' + cx, v = fy y'' + cy. The paper's k1, k2, k5 are OpenCV's k1, k2, k3
(radial, eq. 3) and its k3, k4 are OpenCV's p1, p2 (tangential, eq. 4); eq. (5) adds the two. OpenCV's
D = (k1, k2, p1, p2, k3).

Two lens models (``StereoCalibration.model``): ``"pinhole"``, the model above (what ``rovlib
calibrate`` fits and every file without a ``model`` key holds), and ``"fisheye"``, the
equidistant (Kannala–Brandt) model of ``cv2.fisheye`` and Kalibr's ``pinhole-equi``: the angle θ
of a ray to the optical axis is distorted to θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸) and
x'' = (θd / r) x', y'' = (θd / r) y', D = (k1, k2, k3, k4). Every undistortion and
rectification takes the OpenCV family of the rig's model (``cv2.undistortPoints`` /
``cv2.fisheye.undistortPoints``, ``cv2.initUndistortRectifyMap`` /
``cv2.fisheye.initUndistortRectifyMap``); after rectification both give one pinhole pair, so
the rest of rovlib never sees the lens. How a fisheye rig is rectified: ``rectified``.

Conventions: T is in metres and maps left-camera to right-camera coordinates, x_r = R x_l + T, so a
right camera to the right of the left one has T_x = -baseline. The file is OpenCV FileStorage YAML with
the keys of OpenCV's own stereo sample; ``rovlib.calibration.formats.load`` reads OpenCV's files too.

References: Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000;
D. C. Brown, "Decentering distortion of lenses", Photogramm. Eng. 32(3), 1966; OpenCV
``samples/cpp/stereo_calib.cpp``; Bouguet's rectification as in ``cv2.stereoRectify``.
"""

from __future__ import annotations

import glob
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rovlib.core.errors import RovlibError, require_positive
from rovlib.core.images import check_pair_numbers, read_gray

MIN_PAIRS = 5  # Zhang's method needs three views; five keep the stereo estimate well conditioned
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
STEREO_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-9)
_MATRICES = ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q")
MODELS = ("pinhole", "fisheye")  # OpenCV's pinhole + Brown (radtan); cv2.fisheye (equidistant)
RECTIFY_GRID = 9  # border points per side of the valid-region test, as cv2.stereoRectify's


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """A calibrated, rectified stereo rig. Matrices as OpenCV returns them; T in metres."""

    image_size: tuple[int, int]  # (width, height)
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    E: np.ndarray
    F: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    rms: float
    model: str = "pinhole"  # the lens model of both cameras, one of MODELS

    def __post_init__(self):
        if self.model not in MODELS:
            raise RovlibError(f"calibration lens model {self.model!r} is not one of "
                              f"{', '.join(MODELS)}")
        if self.model == "fisheye":
            for name in ("D1", "D2"):
                if np.size(getattr(self, name)) != 4:
                    raise RovlibError(f"a fisheye calibration's {name} must hold 4 coefficients "
                                      f"(k1..k4), got {np.size(getattr(self, name))}")

    @property
    def baseline(self) -> float:
        """Distance between the optical centres, metres."""
        return float(np.linalg.norm(self.T))

    @property
    def rectified_focal_px(self) -> float:
        """f of the canonical rig after rectification (eq. 6: Z = b f / d)."""
        return float(self.P1[0, 0])

    def save(self, path: str | os.PathLike) -> None:
        """Write OpenCV FileStorage YAML; written aside and renamed, so never half a file."""
        path = check_calibration_path(path)
        handle, partial = tempfile.mkstemp(suffix=path.suffix, dir=path.parent, prefix=".partial-")
        os.close(handle)
        try:
            storage = cv2.FileStorage(partial, cv2.FILE_STORAGE_WRITE)
            storage.write("image_width", int(self.image_size[0]))
            storage.write("image_height", int(self.image_size[1]))
            for name in _MATRICES:
                storage.write(name, np.asarray(getattr(self, name), dtype=np.float64))
            storage.write("rms", float(self.rms))
            if self.model != "pinhole":  # absent means pinhole: older files and readers agree
                storage.write("model", self.model)
            storage.release()
            os.replace(partial, path)
        finally:
            if os.path.exists(partial):
                os.remove(partial)

    def rectifier(self) -> Rectifier:
        """Undistort-and-rectify maps for both cameras, built once for the per-frame loop."""
        return Rectifier(self)

    def save_ros_camera_info(self, folder: str | os.PathLike, names=("left", "right")) -> list[Path]:
        """ROS ``camera_info`` YAML, one file per camera (rectified P): distortion_model
        plumb_bob (k1, k2, p1, p2, k3) for a pinhole rig, equidistant (k1..k4, as ROS's
        image_geometry reads it with ``cv::fisheye``) for a fisheye rig."""
        folder = Path(folder)
        if not folder.is_dir():
            raise RovlibError(f"folder {folder} for the ROS camera_info files does not exist")
        written = []
        distortion_model, coefficients = ("plumb_bob", 5) if self.model == "pinhole" else \
            ("equidistant", 4)
        for name, K, D, Rr, P in ((names[0], self.K1, self.D1, self.R1, self.P1),
                                  (names[1], self.K2, self.D2, self.R2, self.P2)):
            text = "\n".join([
                f"image_width: {self.image_size[0]}",
                f"image_height: {self.image_size[1]}",
                f"camera_name: {name}",
                _ros_matrix("camera_matrix", K),
                f"distortion_model: {distortion_model}",
                _ros_matrix("distortion_coefficients", np.ravel(D)[None, :coefficients]),
                _ros_matrix("rectification_matrix", Rr),
                _ros_matrix("projection_matrix", P),
            ]) + "\n"
            target = folder / f"{name}.yaml"
            partial = target.with_suffix(".yaml.partial")
            partial.write_text(text)
            partial.replace(target)
            written.append(target)
        return written


def undistort_rectify_map(model: str, K, D, R, P, size,
                          map_type: int = cv2.CV_16SC2) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (``map_type``: CV_16SC2, or CV_32FC1 for two float maps) from the
    rectified image of camera matrix P to the raw image of a camera (K, D) of lens ``model``:
    ``cv2.initUndistortRectifyMap`` or its fisheye twin."""
    if model == "fisheye":
        return cv2.fisheye.initUndistortRectifyMap(np.asarray(K, np.float64),
                                                   np.asarray(D, np.float64), R, P, size,
                                                   map_type)
    return cv2.initUndistortRectifyMap(K, D, R, P, size, map_type)


def undistort_points(model: str, pixels, K, D, R=None, P=None) -> np.ndarray:
    """Raw pixels (N x 2) of a camera (K, D) of lens ``model`` to rectified pixels of P (or to
    normalised coordinates without R and P): ``cv2.undistortPoints`` or its fisheye twin."""
    points = _points(pixels)
    if model == "fisheye":
        return cv2.fisheye.undistortPoints(points, np.asarray(K, np.float64),
                                           np.asarray(D, np.float64), R=R, P=P).reshape(-1, 2)
    return cv2.undistortPoints(points, K, D, R=R, P=P).reshape(-1, 2)


def project_points(calibration: StereoCalibration, points: np.ndarray, side: int = 0
                   ) -> np.ndarray:
    """Points (N x 3) in camera ``side``'s own frame (0 left, 1 right) to its raw pixels (N x 2),
    through its lens: ``cv2.projectPoints`` or ``cv2.fisheye.projectPoints``."""
    c = calibration
    K, D = (c.K1, c.D1) if side == 0 else (c.K2, c.D2)
    points = np.asarray(points, np.float64).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if c.model == "fisheye":
        pixels, _ = cv2.fisheye.projectPoints(points, zero, zero, np.asarray(K, np.float64),
                                              np.asarray(D, np.float64))
    else:
        pixels, _ = cv2.projectPoints(points, zero, zero, np.asarray(K, float),
                                      np.asarray(D, float))
    return pixels.reshape(-1, 2)


def require_pinhole(calibration: StereoCalibration, what: str) -> None:
    """A RovlibError when ``what`` is given a rig whose lens model is not pinhole."""
    if calibration.model != "pinhole":
        raise RovlibError(f"{what} supports pinhole (OpenCV radtan) lenses only; this "
                          f"calibration's lens model is {calibration.model!r}")


def check_calibration_path(path: str | os.PathLike) -> Path:
    """The path a calibration file can be written to, or a RovlibError saying why not.

    The command line calls this before calibrating, so a bad --out fails at once.
    """
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise RovlibError(f"calibration file {path} must end in .yaml or .yml")
    if not path.parent.is_dir():
        raise RovlibError(f"folder {path.parent} for the calibration file does not exist")
    return path


class Rectifier:
    """Applies undistortion and rectification to stereo pairs with maps computed once."""

    def __init__(self, calibration: StereoCalibration):
        self.calibration = calibration
        size = calibration.image_size
        c = calibration
        self._left = undistort_rectify_map(c.model, c.K1, c.D1, c.R1, c.P1, size)
        self._right = undistort_rectify_map(c.model, c.K2, c.D2, c.R2, c.P2, size)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._check_size("left", left)
        self._check_size("right", right)
        return (cv2.remap(left, *self._left, cv2.INTER_LINEAR),
                cv2.remap(right, *self._right, cv2.INTER_LINEAR))

    @property
    def maps(self):
        """The left and right maps, as ``cv2.remap`` takes them."""
        return self._left, self._right

    def rectify_left(self, image: np.ndarray) -> np.ndarray:
        """The left image alone, undistorted and rectified with the left map (monocular methods)."""
        self._check_size("left", image)
        return cv2.remap(image, *self._left, cv2.INTER_LINEAR)

    def _check_size(self, view: str, image: np.ndarray) -> None:
        size = self.calibration.image_size
        if image.shape[1::-1] != tuple(size):
            raise RovlibError(f"{view} image is {image.shape[1]}x{image.shape[0]}, the "
                              f"calibration is for {size[0]}x{size[1]}")



@dataclass(frozen=True)
class Views:
    """Chessboard corners found in stereo pairs, with what was skipped and why."""

    names: list[tuple[str, str]]               # (left, right) file of each usable pair
    left: list[np.ndarray]                     # corners per usable pair, N x 1 x 2, float32
    right: list[np.ndarray]
    image_size: tuple[int, int]
    skipped: list[str] = field(default_factory=list)  # "left03.jpg/right03.jpg: not found in right"


@dataclass(frozen=True, eq=False)
class CalibrationReport:
    """A calibration and what it took: per-view errors, RMS of each step, views left out."""

    calibration: StereoCalibration
    views: Views
    used: list[int]                 # indices into views.names of the pairs in the final fit
    rejected: list[str]             # pairs dropped as reprojection-error outliers
    rms_left: float
    rms_right: float
    per_view_error: np.ndarray      # stereo RMS per used pair, pixels (left and right together)


def pair_files(left_pattern: str, right_pattern: str) -> list[tuple[str, str]]:
    """Left and right image files from two globs, paired in sorted name order."""
    left = sorted(glob.glob(os.path.expanduser(left_pattern)))
    right = sorted(glob.glob(os.path.expanduser(right_pattern)))
    for side, files, pattern in (("left", left, left_pattern), ("right", right, right_pattern)):
        if not files:
            raise RovlibError(f"no {side} images match {pattern!r}")
    if len(left) != len(right):
        raise RovlibError(f"{len(left)} left images ({left_pattern!r}) but {len(right)} right "
                          f"images ({right_pattern!r}): they must pair up one to one")
    check_pair_numbers(left, right)
    return list(zip(left, right))


def find_corners(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Inner chessboard corners (N x 1 x 2, float32) refined to sub-pixel, or None."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), SUBPIX_CRITERIA)


def find_views(pairs: list[tuple[str, str]], pattern: tuple[int, int]) -> Views:
    """Corners in each pair; a pair where either view lacks the pattern is skipped and named."""
    names, left_corners, right_corners, skipped = [], [], [], []
    size = None
    for left_path, right_path in pairs:
        images = (read_gray(left_path), read_gray(right_path))
        for path, image in zip((left_path, right_path), images):
            shape = image.shape[1::-1]
            if size is None:
                size = shape
            elif shape != size:
                raise RovlibError(f"image {path} is {shape[0]}x{shape[1]}, but the first image "
                                  f"is {size[0]}x{size[1]}: all views must have one size")
        found = [find_corners(image, pattern) for image in images]
        missing = [side for side, corners in zip(("left", "right"), found) if corners is None]
        label = f"{Path(left_path).name}/{Path(right_path).name}"
        if missing:
            skipped.append(f"{label}: pattern not found in {' and '.join(missing)}")
            continue
        names.append((left_path, right_path))
        left_corners.append(found[0])
        right_corners.append(found[1])
    return Views(names, left_corners, right_corners, size, skipped)


def board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    """Inner-corner coordinates on the board (z = 0), metres, in findChessboardCorners' order."""
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return grid


def calibrate(views: Views, pattern: tuple[int, int], square: float,
              reject_outliers: bool = True) -> CalibrationReport:
    """Mono calibration of each camera (Zhang), then the pair; outlier views dropped once.

    A pair is an outlier when its stereo reprojection RMS exceeds both 1 px and the median plus
    five median absolute deviations of all pairs: a robust rule that keeps a good set intact.
    """
    square = require_positive("square size", square)
    if len(views.names) < MIN_PAIRS:
        raise RovlibError(f"the pattern was found in only {len(views.names)} pair(s), at least "
                          f"{MIN_PAIRS} are needed" + _skipped_suffix(views))
    used = list(range(len(views.names)))
    fit = _fit(views, used, pattern, square)
    rejected = []
    if reject_outliers:
        errors = fit[-1]
        median = np.median(errors)
        spread = np.median(np.abs(errors - median))
        outliers = [i for i, e in zip(used, errors) if e > max(1.0, median + 5 * spread)]
        if outliers and len(used) - len(outliers) >= MIN_PAIRS:
            rejected = [f"{Path(views.names[i][0]).name}/{Path(views.names[i][1]).name}"
                        for i in outliers]
            used = [i for i in used if i not in outliers]
            fit = _fit(views, used, pattern, square)
    calibration, rms_left, rms_right, per_view = fit
    return CalibrationReport(calibration, views, used, rejected, rms_left, rms_right, per_view)


def calibrate_files(left_pattern: str, right_pattern: str, pattern: tuple[int, int],
                    square: float, reject_outliers: bool = True) -> CalibrationReport:
    """``rovlib calibrate``: pair files, find corners, calibrate, rectify."""
    require_positive("square size", square)
    if len(pattern) != 2 or min(pattern) < 2:
        raise RovlibError(f"pattern must be inner corners COLSxROWS, each at least 2, got {pattern}")
    views = find_views(pair_files(left_pattern, right_pattern), pattern)
    return calibrate(views, pattern, square, reject_outliers)


def _fit(views: Views, used: list[int], pattern, square):
    objects = [board_points(pattern, square)] * len(used)
    left = [views.left[i] for i in used]
    right = [views.right[i] for i in used]
    size = views.image_size
    rms_left, K1, D1, _, _ = cv2.calibrateCamera(objects, left, size, None, None)
    rms_right, K2, D2, _, _ = cv2.calibrateCamera(objects, right, size, None, None)
    # Intrinsics from the mono fits are refined together with R, T (OpenCV's recommended path).
    result = cv2.stereoCalibrateExtended(
        objects, left, right, K1, D1, K2, D2, size, None, None,
        flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=STEREO_CRITERIA)
    # OpenCV 4.x and 5.x differ in whether the per-view rvecs/tvecs come back before the errors.
    rms, K1, D1, K2, D2, R, T, E, F = result[:9]
    per_view = result[-1]
    calibration = rectified(size, K1, D1, K2, D2, R, T, float(rms), E, F)
    per_pair = np.sqrt((np.asarray(per_view, float) ** 2).mean(axis=1))
    return calibration, float(rms_left), float(rms_right), per_pair


def rectified(size: tuple[int, int], K1, D1, K2, D2, R, T, rms: float = math.nan, E=None,
              F=None, model: str = "pinhole") -> StereoCalibration:
    """The calibration of a rig given what it is (intrinsics, distortion, x_r = R x_l + T):
    Bouguet's rectification by ``cv2.stereoRectify`` with zero disparity at infinity and only
    valid pixels (alpha = 0), as ``rovlib calibrate`` rectifies; E and F from R and T unless
    given (``cv2.stereoCalibrate``'s own).

    A ``"fisheye"`` rig is rectified by ``cv2.fisheye.stereoRectify`` (CALIB_ZERO_DISPARITY, the
    image size kept, balance 0): the same rotations R1, R2 as ``cv2.stereoRectify``'s and
    one focal length for both cameras; then the focal length is scaled as ``cv2.stereoRectify``
    does for alpha = 0, so that the rectified images hold only valid pixels (``_valid_scale``:
    the inner rectangle of a 9 x 9 grid of each raw image's border, undistorted by
    ``cv2.fisheye.undistortPoints``). What differs from the pinhole path: the principal point
    centres the raw images' edge midpoints (fisheye's ``balance``) where ``cv2.stereoRectify``
    centres their corners (a fisheye's corners may lie beyond 90° from the axis), and
    ``cv2.fisheye.stereoRectify`` rectifies to horizontal rows only (a vertical rig is turned
    by 90°)."""
    if model not in MODELS:
        raise RovlibError(f"calibration lens model {model!r} is not one of {', '.join(MODELS)}")
    K1, K2, R = (np.asarray(a, np.float64).reshape(3, 3) for a in (K1, K2, R))
    D1, D2 = (np.asarray(d, np.float64).reshape(1, -1) for d in (D1, D2))
    T = np.asarray(T, np.float64).reshape(3, 1)
    if model == "fisheye":
        R1, R2, P1, P2, Q = _fisheye_rectify(K1, D1, K2, D2, tuple(size), R, T)
    else:
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, tuple(size), R, T,
                                                    flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    if E is None or F is None:
        E, F = essential_and_fundamental(K1, K2, R, T)
    return StereoCalibration(tuple(int(v) for v in size), K1, D1, K2, D2, R, T, E, F, R1, R2,
                             P1, P2, Q, float(rms), model)


def _fisheye_rectify(K1, D1, K2, D2, size, R, T):
    """R1, R2, P1, P2, Q of a fisheye rig (``rectified``)."""
    if D1.size != 4 or D2.size != 4:
        raise RovlibError(f"a fisheye rig's distortion must be 4 coefficients (k1..k4) per "
                          f"camera, got {D1.size} and {D2.size}")
    R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(K1, D1, K2, D2, size, R, T,
                                                  cv2.CALIB_ZERO_DISPARITY, newImageSize=size,
                                                  balance=0.0, fov_scale=1.0)
    scale = max(_valid_scale(K1, D1, R1, P1, size), _valid_scale(K2, D2, R2, P2, size))
    P1, P2 = P1.copy(), P2.copy()
    f = P1[0, 0] * scale
    P1[0, 0] = P1[1, 1] = P2[0, 0] = P2[1, 1] = f
    P2[0, 3] *= scale  # f times the rectified baseline t_x
    tx = P2[0, 3] / f
    cx1, cy1, cx2 = P1[0, 2], P1[1, 2], P2[0, 2]
    Q = np.array([[1.0, 0.0, 0.0, -cx1], [0.0, 1.0, 0.0, -cy1], [0.0, 0.0, 0.0, f],
                  [0.0, 0.0, -1.0 / tx, (cx1 - cx2) / tx]])
    return R1, R2, P1, P2, Q


def _valid_scale(K, D, R, P, size) -> float:
    """The factor on P's focal length (about its principal point) after which every rectified
    pixel comes from inside the raw image: cv2.stereoRectify's alpha = 0 (its
    icvGetRectangles), with the fisheye lens."""
    width, height = size
    n = RECTIFY_GRID
    grid = np.array([[i * width / (n - 1), j * height / (n - 1)]
                     for j in range(n) for i in range(n)])
    border = undistort_points("fisheye", grid, K, D, R=R, P=P).reshape(n, n, 2)
    x0, x1 = border[:, 0, 0].max(), border[:, -1, 0].min()
    y0, y1 = border[0, :, 1].max(), border[-1, :, 1].min()
    cx, cy = P[0, 2], P[1, 2]
    if not (np.isfinite(border).all() and x0 < cx < x1 and y0 < cy < y1):
        raise RovlibError("this fisheye lens's view is too wide to rectify to a pinhole pair: "
                          "the raw image's border does not surround the rectified centre")
    return max(cx / (cx - x0), cy / (cy - y0), (width - cx) / (x1 - cx),
               (height - cy) / (y1 - cy))


def essential_and_fundamental(K1, K2, R, T) -> tuple[np.ndarray, np.ndarray]:
    """E = [T]x R and F = K2^-T E K1^-1 scaled to F[2,2] = 1 (as ``cv2.stereoCalibrate``
    returns them), so that x_r^T F x_l = 0 for corresponding pixels."""
    t = np.asarray(T, float).ravel()
    cross = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    E = cross @ np.asarray(R, float)
    F = np.linalg.inv(np.asarray(K2, float)).T @ E @ np.linalg.inv(np.asarray(K1, float))
    return E, F / F[2, 2] if F[2, 2] != 0 else F


def rectify_points(calibration: StereoCalibration, left_px: np.ndarray, right_px: np.ndarray):
    """Raw pixel coordinates (N x 2) of each camera to rectified pixel coordinates."""
    c = calibration
    return (undistort_points(c.model, left_px, c.K1, c.D1, R=c.R1, P=c.P1),
            undistort_points(c.model, right_px, c.K2, c.D2, R=c.R2, P=c.P2))


def triangulate(calibration: StereoCalibration, left_px: np.ndarray, right_px: np.ndarray):
    """Raw-pixel correspondences to 3-D points (N x 3, metres, rectified left camera frame).

    Rectifies the points, then applies eq. (6), Z = b f / d, through the reprojection matrix Q.
    Also returns the rectified row difference y_left - y_right, which is zero for a perfect rig.
    """
    left, right = rectify_points(calibration, left_px, right_px)
    disparity = left[:, 0] - right[:, 0]
    homogeneous = np.column_stack([left, disparity, np.ones(len(left))]) @ calibration.Q.T
    return homogeneous[:, :3] / homogeneous[:, 3:4], left[:, 1] - right[:, 1]


def adjacent_distances(points: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Distances between neighbouring inner corners along rows and columns of the board."""
    cols, rows = pattern
    grid = points.reshape(rows, cols, 3)
    return np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel(),
                           np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel()])


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix, degrees."""
    return math.degrees(float(np.linalg.norm(cv2.Rodrigues(np.asarray(R, float))[0])))


def _skipped_suffix(views: Views) -> str:
    return "; skipped: " + "; ".join(views.skipped) if views.skipped else ""


def _points(px: np.ndarray) -> np.ndarray:
    return np.asarray(px, np.float64).reshape(-1, 1, 2)


def _ros_matrix(name: str, matrix: np.ndarray) -> str:
    matrix = np.atleast_2d(np.asarray(matrix, float))
    data = ", ".join(repr(float(v)) for v in matrix.ravel())  # every digit: read back exactly
    return f"{name}:\n  rows: {matrix.shape[0]}\n  cols: {matrix.shape[1]}\n  data: [{data}]"
