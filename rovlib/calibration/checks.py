"""Whether a calibration can be a real stereo rig: bounds on its image size, focal lengths,
principal points, distortion, rotation and baseline, checked as it is read
(``rovlib.calibration.formats``), before anything is sized by it.

Why bounds at all: every number in a calibration file sizes or scales something downstream. An
image width of 99,999,999 px reaches ``cv2.initUndistortRectifyMap``, which allocates 230 GB for
its maps; a T written in millimetres (an 80 mm rig read as 80 m) gives distances a thousand
times too large without any error; a focal length of 0 or a rotation that is not one gives
NaN rectifications. The bounds are wide (any camera an ROV carries is well inside them) and each
refusal names the value and the bound, so a genuine oddity is one edit away from being read.
"""

from __future__ import annotations

import numpy as np

from rovlib.core.errors import RovlibError

MAX_IMAGE_SIDE_PX = 16384        # the widest machine-vision sensors are about 14,000 px
MAX_IMAGE_PIXELS = 100_000_000   # the rectification maps take 12 bytes a pixel: 1.2 GB here
FOCAL_PER_SIDE = (1 / 100, 100)  # f / image side: a field of view from about 180° to 0.6°
MAX_DISTORTION = 1000.0          # |coefficient|; fitted rational models reach tens at most
ROTATION_TOLERANCE = 1e-3        # |R Rᵀ - I| in any entry: six printed digits pass
BASELINE_M = (1e-3, 10.0)        # T is in metres: 1 mm to 10 m


def rig(where: str, size, model: str, K1, D1, K2, D2, R, T) -> None:
    """Refuse, naming ``where`` (e.g. "calibration file rig.yaml"), a rig that cannot be real:
    the image size first, so that nothing is allocated for an absurd one."""
    check_size(where, size)
    for side, K, D in (("K1", K1, D1), ("K2", K2, D2)):
        check_camera(where, side, K, D, size)
    check_rotation(where, "R", R)
    check_baseline(where, "T", float(np.linalg.norm(np.asarray(T, float))))


def check_size(where: str, size) -> None:
    width, height = (int(v) for v in size)
    if not (1 <= width <= MAX_IMAGE_SIDE_PX and 1 <= height <= MAX_IMAGE_SIDE_PX) or \
            width * height > MAX_IMAGE_PIXELS:
        raise RovlibError(f"{where}: an image of {width} x {height} px is beyond any camera "
                          f"(at most {MAX_IMAGE_SIDE_PX} px a side and "
                          f"{MAX_IMAGE_PIXELS / 1e6:.0f} Mpx)")


def check_camera(where: str, name: str, K, D, size) -> None:
    """A camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] whose focal lengths suit the image
    size and whose principal point lies within one image of the image, and distortion
    coefficients within ``MAX_DISTORTION``."""
    K = np.asarray(K, float)
    width, height = size
    if not np.allclose(K[1, 0], 0) or not np.allclose(K[2], (0, 0, 1)):
        raise RovlibError(f"{where}: {name} is not a camera matrix (its last rows must be "
                          f"[0, fy, cy] and [0, 0, 1], got {np.round(K[1:], 6).tolist()})")
    low, high = FOCAL_PER_SIDE
    for label, f, side in (("fx", K[0, 0], width), ("fy", K[1, 1], height)):
        if not low * side <= f <= high * side:
            raise RovlibError(f"{where}: {name}'s {label} = {f:g} px is impossible for an image "
                              f"{side} px across (from {low * side:g} to {high * side:g})")
    for label, c, side in (("cx", K[0, 2], width), ("cy", K[1, 2], height)):
        if not -side <= c <= 2 * side:
            raise RovlibError(f"{where}: {name}'s principal point {label} = {c:g} px lies "
                              f"far outside the {side} px image")
    if abs(K[0, 1]) > K[0, 0]:
        raise RovlibError(f"{where}: {name}'s skew {K[0, 1]:g} exceeds its fx")
    D = np.asarray(D, float)
    if np.abs(D).max(initial=0) > MAX_DISTORTION:
        raise RovlibError(f"{where}: distortion of {name} ({np.round(D.ravel(), 6).tolist()}) "
                          f"exceeds {MAX_DISTORTION:g} in size: not a lens")


def check_rotation(where: str, name: str, R) -> None:
    R = np.asarray(R, float)
    if np.abs(R @ R.T - np.eye(3)).max() > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise RovlibError(f"{where}: {name} is not a rotation (R Rᵀ = I and det R = 1 within "
                          f"{ROTATION_TOLERANCE:g})")


def check_baseline(where: str, name: str, baseline: float) -> None:
    low, high = BASELINE_M
    if not low <= baseline <= high:
        raise RovlibError(f"{where}: the baseline |{name}| = {baseline:g} m is outside "
                          f"{low:g}-{high:g} m (T is in metres)")


def rectification(where: str, calibration):
    """``calibration`` itself if its rectification (R1 R2 P1 P2 Q, as written or as computed)
    is one: rotations, one finite positive focal length suiting the image, a baseline within
    bounds, finite E, F and Q; else a RovlibError naming ``where``."""
    c = calibration
    for name in ("R1", "R2"):
        check_rotation(where, name, getattr(c, name))
    for name in ("P1", "P2", "Q", "E", "F"):
        if not np.all(np.isfinite(getattr(c, name))):
            raise RovlibError(f"{where}: {name} holds a number that is not finite")
    f = float(c.P1[0, 0])
    low, high = FOCAL_PER_SIDE
    side = max(c.image_size)
    if not low * min(c.image_size) <= f <= high * side or \
            not np.allclose([c.P1[1, 1], c.P2[0, 0], c.P2[1, 1]], f):
        raise RovlibError(f"{where}: the rectified focal length (P1, P2) is {f:g} px: not one "
                          f"focal length that suits a {c.image_size[0]} x {c.image_size[1]} image")
    check_baseline(where, "P2[0:2, 3] / f", float(np.hypot(c.P2[0, 3], c.P2[1, 3]) / f))
    return c
