"""Chessboard views through a known, distorted stereo rig, with an underwater look.

Ground truth for ``rovlib.calibration.rectification``: the tests calibrate these renders and must recover the rig.
Each output pixel of a camera is traced back through the lens (``cv2.undistortPoints`` inverts the
Brown–Conrady model of ``rovlib.calibration.rectification``) to a ray, the ray meets the board plane through the
board's homography, and the board is sampled there with 3x3 supersampling, so the image is distorted
exactly as OpenCV's model says. The underwater look is a crude form of the image-formation model
(Jaffe–McGlamery): the board's contrast is scaled down and a veiling backscatter added, then a
Gaussian blur for forward scattering and defocus, and sensor noise. The full model with distance-
dependent attenuation belongs to ``rovlib.sim.camera``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rovlib.core import config
from rovlib.calibration.rectification import board_points
from rovlib.core.errors import RovlibError

SUPERSAMPLE = 3


@dataclass(frozen=True, eq=False)
class StereoRig:
    """The truth a calibration should recover. T maps left to right: x_r = R x_l + T (metres)."""

    image_size: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray


@dataclass(frozen=True)
class Water:
    """Underwater look: contrast kept, backscatter veil (0-1), blur sigma (px), noise sigma (0-1)."""

    contrast: float = 0.45
    backscatter: float = 0.3
    blur_px: float = 1.2
    noise: float = 0.02


def example_rig() -> StereoRig:
    """A 768x576 rig like the paper's: 864 px focal length, 120 mm baseline, barrel distortion."""
    K1 = np.array([[864.0, 0, 390.0], [0, 861.0, 284.0], [0, 0, 1]])
    K2 = np.array([[870.0, 0, 380.0], [0, 868.0, 291.0], [0, 0, 1]])
    D1 = np.array([[-0.28, 0.11, 0.0008, -0.0005, -0.02]])
    D2 = np.array([[-0.26, 0.09, -0.0006, 0.0004, -0.01]])
    R = cv2.Rodrigues(np.radians([0.4, -0.7, 0.3]))[0]
    T = np.array([[-0.120], [0.0015], [0.002]])
    return StereoRig((config.IMAGE_WIDTH_PX, config.IMAGE_HEIGHT_PX), K1, D1, K2, D2, R, T)


def board_poses(count: int, rng: np.random.Generator, pattern=(9, 6), square=0.03,
                distance=(0.55, 0.9)) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses (rotation, translation: board -> left camera) centred in view and tilted.

    Tilts of up to about 35 degrees about both board axes make the focal length observable
    (Zhang's method needs views that are not all parallel).
    """
    cols, rows = pattern
    centre = np.array([(cols - 1) * square / 2, (rows - 1) * square / 2, 0.0])
    poses = []
    for _ in range(count):
        angles = np.radians([rng.uniform(-35, 35), rng.uniform(-35, 35), rng.uniform(-20, 20)])
        rotation = cv2.Rodrigues(angles)[0]
        position = np.array([rng.uniform(-0.04, 0.0), rng.uniform(-0.03, 0.03),
                             rng.uniform(*distance)])
        # Centre of the board at `position`, i.e. a little left of the rig's middle (x_r = x_l - b).
        poses.append((rotation, position - rotation @ centre))
    return poses


def render_pair(rig: StereoRig, pose: tuple[np.ndarray, np.ndarray], pattern=(9, 6),
                square=0.03, water: Water = Water(), rng: np.random.Generator | None = None,
                supersample: int = SUPERSAMPLE):
    """Left and right 8-bit grey images of the board at ``pose`` (board -> left camera).

    ``supersample`` x ``supersample`` samples per pixel (1: nine times faster, edges aliased
    before the blur)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    rotation, translation = pose
    right_rotation = rig.R @ rotation
    right_translation = rig.R @ translation + rig.T.ravel()
    return (_render(rig.K1, rig.D1, rig.image_size, rotation, translation, pattern, square, water,
                    rng, supersample),
            _render(rig.K2, rig.D2, rig.image_size, right_rotation, right_translation, pattern,
                    square, water, rng, supersample))


def true_corners(rig: StereoRig, pose, pattern=(9, 6), square=0.03):
    """Where the board's inner corners project in each raw (distorted) image, N x 2."""
    rotation, translation = pose
    points = board_points(pattern, square).astype(np.float64)
    left, _ = cv2.projectPoints(points, cv2.Rodrigues(rotation)[0], translation, rig.K1, rig.D1)
    right, _ = cv2.projectPoints(points, cv2.Rodrigues(rig.R @ rotation)[0],
                                 rig.R @ translation + rig.T.ravel(), rig.K2, rig.D2)
    return left.reshape(-1, 2), right.reshape(-1, 2)


_ray_cache: dict = {}


def pixel_rays(K: np.ndarray, D: np.ndarray, size: tuple[int, int],
               supersample: int = SUPERSAMPLE) -> np.ndarray:
    """Normalised ideal coordinates (x, y, 1) of samples of the distorted image, row by row.

    ``supersample`` x ``supersample`` samples per pixel, centred on it; with 1, one ray through each
    pixel centre (OpenCV's convention: pixel (0, 0) is centred at coordinates (0, 0)). Also used by
    ``rovlib.sim.camera``.
    """
    width, height = size
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    u = (np.arange(width)[:, None] + offsets).ravel()
    v = (np.arange(height)[:, None] + offsets).ravel()
    uu, vv = np.meshgrid(u, v)
    pixels = np.stack([uu.ravel(), vv.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    ideal = cv2.undistortPoints(pixels, K, D, criteria=criteria).reshape(-1, 2)
    return np.column_stack([ideal, np.ones(len(ideal))])


def cached_pixel_rays(K: np.ndarray, D: np.ndarray, size: tuple[int, int],
          supersample: int = SUPERSAMPLE) -> np.ndarray:
    """``pixel_rays`` (3x3 supersampling by default), cached for the rig being rendered (the
    simulator's cameras share it: one ray per pixel)."""
    key = (K.tobytes(), D.tobytes(), size, supersample)
    if key not in _ray_cache:
        same = [k for k in _ray_cache if k[3] == supersample]
        if len(same) >= 2:  # a stereo rig's two cameras per sampling; older rigs are dropped
            _ray_cache.pop(same[0])
        _ray_cache[key] = pixel_rays(K, D, size, supersample)
    return _ray_cache[key]


def _render(K, D, size, rotation, translation, pattern, square, water, rng,
            supersample: int = SUPERSAMPLE):
    if isinstance(supersample, bool) or int(supersample) != supersample or supersample < 1:
        raise RovlibError(f"supersample must be a whole number >= 1, got {supersample!r}")
    supersample = int(supersample)
    if water.contrast <= 0 or not 0 <= water.backscatter < 1:
        raise RovlibError("water contrast must be positive and backscatter within [0, 1)")
    rays = cached_pixel_rays(K, D, size, supersample)
    # A ray (x, y, 1) meets the board plane at board coordinates H^-1 (x, y, 1).
    homography = np.column_stack([rotation[:, 0], rotation[:, 1], translation])
    board = rays @ np.linalg.inv(homography).T
    in_front = board[:, 2] > 0
    s = board[:, 0] / np.where(in_front, board[:, 2], 1.0)
    t = board[:, 1] / np.where(in_front, board[:, 2], 1.0)
    cols, rows = pattern
    on_board = in_front & (s > -square) & (s < cols * square) & (t > -square) & (t < rows * square)
    black = (np.floor(s / square) + np.floor(t / square)) % 2 == 0
    margin = in_front & (s > -2 * square) & (s < (cols + 1) * square) \
        & (t > -2 * square) & (t < (rows + 1) * square)
    reflectance = np.where(on_board & black, 0.05, np.where(margin, 0.95, 0.5))
    width, height = size
    image = reflectance.reshape(height, supersample, width, supersample).mean(axis=(1, 3))
    image = water.contrast * image + water.backscatter
    if water.blur_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), water.blur_px)
    image = image + rng.normal(0.0, water.noise, image.shape)
    return np.clip(np.round(image * 255), 0, 255).astype(np.uint8)
