"""A second, independent renderer: a flat bottom papered with real photographs, seen by a stereo rig.

The out-of-sample study (``rovlib.studies.outofsample``) flies its test flights here, so that what ``fast``
was tuned on (``rovlib.sim.camera``'s ray caster over ``rovlib.sim.scene``'s EUVP mosaic) and what it
is judged on share no rendering code, no texture and no trajectory generator. It shares with the
simulator only the calibration it is handed (``StereoCalibration``) and ``rovlib.calibration.geometry``'s camera
mount.

Geometry. The bottom is the plane z = ``depth_m`` of the NED world. Each pixel's ray is found once
per camera by ``cv2.undistortPoints`` (the Brown/radtan model of the calibration: the images come
out distorted, as a real camera's) and, per frame, rotated into the world and cut with the plane
(t = (D - p_z) / d_z); the hit's (north, east) index the photo mosaic, sampled by ``cv2.remap``
with wrapping from the level of its image pyramid whose texels are no smaller than the pixel's
footprint (trilinear between two levels, so that a dive changes the blur smoothly).

Radiometry (a single-scattering model, Jaffe 1990 / McGlamery 1980, reduced to what a downward
camera sees): I = g (ρ L cos⁴α e^{-c r} + B (1 - e^{-c r})) + o + n, with ρ the mosaic's albedo,
L the light, α the ray's angle off the axis (natural vignetting), c the water's attenuation, r the
ray's length, B the veil, then forward scatter as a Gaussian blur, each camera's own gain g and
offset o (unmatched auto-exposure), white noise n and 8-bit quantisation. ``CLEAR`` is pool water,
``MURKY`` coastal water (c = 1.0 /m: at 1 m a third of the bottom's contrast is left).

The mosaic (``mosaic``) pastes photographs at random positions, scales, rotations and mirrorings
on a jittered grid over a torus, each feathered into the ones below it (painter's order), so that
it tiles seamlessly; one photograph covers 0.15–0.6 m of bottom. ``photographs(split, family)`` are
the grey images of a split: the development and test splits use different photographs
(docs/design.md § Out of sample).

References: J. S. Jaffe, IEEE J. Oceanic Eng. 15(2), 1990; B. L. McGlamery, Proc. SPIE 208, 1980;
Islam, Xia & Sattar, IEEE RA-L 5(2), 2020 (EUVP); Neyestani et al., IEEE I2MTC 2025 (SUBVO).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from rovlib.calibration.rectification import StereoCalibration
from rovlib.core.data import data_path
from rovlib.core.errors import RovlibError

TEXEL_M = 0.5e-3  # metres of bottom per texel of the mosaic's finest level
MOSAIC_TEXELS = 6144  # the mosaic's period: 3.07 m, more than the view from 2 m (1.8 x 1.3 m)
LEVELS = 5  # pyramid levels: texels of 0.5, 1, 2, 4, 8 mm
#: the photographs of each split and family: (folder under data/, file names)
SPLITS = {
    "development": {"seabed": ("underwater_euvp/raw", [f"{k}.jpg" for k in range(1, 7)]),
                    "pool": ("subvo_pool/images", None)},
    "test": {"seabed": ("underwater_euvp/raw", [f"{k}.jpg" for k in range(7, 13)]),
             "pool": ("subvo_pool_holdout/images", None)},
}
#: metres of bottom one photograph of a family covers (its longer side), drawn uniformly
PHOTO_SPAN_M = {"seabed": (0.15, 0.3), "pool": (0.4, 0.6)}


@dataclass(frozen=True)
class Water:
    """Attenuation c (1/m), veil B, light L (0..1), forward-scatter blur (px), noise (DN)."""

    attenuation: float
    veil: float
    light: float
    blur_px: float
    noise_dn: float


CLEAR = Water(attenuation=0.15, veil=0.45, light=0.9, blur_px=0.5, noise_dn=1.5)
MURKY = Water(attenuation=1.0, veil=0.55, light=0.7, blur_px=1.2, noise_dn=3.0)
WATERS = {"clear": CLEAR, "murky": MURKY}


def photographs(split: str, family: str) -> list[np.ndarray]:
    """The grey photographs (float32, 0..1) of ``family`` ("seabed", "pool") in ``split``."""
    try:
        folder, names = SPLITS[split][family]
    except KeyError:
        raise RovlibError(f"no photographs for split {split!r} and family {family!r}; splits: "
                          f"{', '.join(SPLITS)}, families: {', '.join(PHOTO_SPAN_M)}") from None
    root = data_path(*folder.split("/"))
    paths = [root / n for n in names] if names else sorted(root.glob("*.jpg"))
    photos = []
    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise RovlibError(f"cannot read photograph {path}")
        if family == "pool":  # SUBVO's burnt-in clock, top left (rovlib.core.data.SUBVO_OVERLAY)
            image = image[40:, :]
        photos.append(image.astype(np.float32) / 255.0)
    return photos


@functools.lru_cache(maxsize=2)
def mosaic(split: str, family: str, seed: int) -> tuple[np.ndarray, ...]:
    """The mosaic's pyramid (``LEVELS`` float32 albedo images, level k of 2^k x ``TEXEL_M``
    texels), periodic with ``MOSAIC_TEXELS`` x ``TEXEL_M`` in both directions (module docstring)."""
    rng = np.random.default_rng(seed)
    photos = photographs(split, family)
    size = MOSAIC_TEXELS
    albedo = np.full((size, size), 0.45, np.float32)
    low, high = PHOTO_SPAN_M[family]
    pitch = int(0.55 * low / TEXEL_M)  # grid pitch: every point is covered at least once
    for row0 in range(0, size, pitch):
        for col0 in range(0, size, pitch):
            photo = photos[rng.integers(len(photos))]
            span = rng.uniform(low, high) / TEXEL_M
            scale = span / max(photo.shape)
            angle = rng.uniform(0, 360)
            patch, alpha = _placed(photo, scale, angle, bool(rng.integers(2)))
            # the photo's own contrast about a common mean: murky, hazy photos stay so
            patch = np.clip(0.45 + (patch - photo.mean()) * rng.uniform(0.8, 1.2), 0.02, 0.98)
            row = (row0 + rng.integers(-pitch // 4, pitch // 4 + 1) - patch.shape[0] // 2)
            col = (col0 + rng.integers(-pitch // 4, pitch // 4 + 1) - patch.shape[1] // 2)
            rows = np.arange(row, row + patch.shape[0]) % size
            cols = np.arange(col, col + patch.shape[1]) % size
            index = np.ix_(rows, cols)
            albedo[index] = albedo[index] * (1 - alpha) + patch * alpha
    levels = [albedo]
    for _ in range(LEVELS - 1):  # wrapped pyramid: the mosaic is a torus
        padded = cv2.copyMakeBorder(levels[-1], 2, 2, 2, 2, cv2.BORDER_WRAP)
        levels.append(cv2.pyrDown(padded)[1:-1, 1:-1])
    return tuple(levels)


def _placed(photo: np.ndarray, scale: float, angle_deg: float, mirror: bool):
    """(patch, alpha): the photo scaled, rotated and maybe mirrored, with a feathered alpha."""
    if mirror:
        photo = photo[:, ::-1]
    h, w = photo.shape
    ramp = max(2.0, 0.12 * min(h, w))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    edge = np.minimum(np.minimum(xx + 0.5, w - 0.5 - xx), np.minimum(yy + 0.5, h - 0.5 - yy))
    feather = np.clip(edge / ramp, 0, 1)
    feather = feather * feather * (3 - 2 * feather)  # smoothstep: no visible seam
    side = int(math.ceil(math.hypot(h, w) * scale)) + 2
    M = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle_deg, scale)
    M[:, 2] += (side - 1) / 2 - np.array([(w - 1) / 2, (h - 1) / 2])
    flags = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    patch = cv2.warpAffine(photo, M, (side, side), flags=flags, borderValue=0)
    alpha = cv2.warpAffine(feather, M, (side, side), flags=cv2.INTER_LINEAR, borderValue=0)
    return patch, alpha


class PhotoRig:
    """The calibrated stereo rig over the photo floor: ``render(pose_left, pose_right)`` gives the
    distorted 8-bit images of both cameras (module docstring). ``calibration`` is the true one."""

    def __init__(self, calibration: StereoCalibration, floor: tuple[np.ndarray, ...],
                 water: Water = CLEAR, depth_m: float = 5.0, seed: int = 0):
        self.calibration = calibration
        self.floor, self.water, self.depth_m = floor, water, float(depth_m)
        self._rng = np.random.default_rng(seed)
        width, height = calibration.image_size
        pixels = np.stack(np.meshgrid(np.arange(width, dtype=np.float64),
                                      np.arange(height, dtype=np.float64)), -1).reshape(-1, 1, 2)
        self._rays = []
        for K, D in ((calibration.K1, calibration.D1), (calibration.K2, calibration.D2)):
            xy = cv2.undistortPoints(pixels, np.asarray(K, float), np.asarray(D, float),
                                     criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                               40, 1e-10)).reshape(-1, 2)
            rays = np.column_stack([xy, np.ones(len(xy))]).astype(np.float32)
            cos4 = ((1.0 / (1.0 + (xy ** 2).sum(1))) ** 2).astype(np.float32)  # cos^4 of the ray
            self._rays.append((rays, cos4, np.linalg.norm(rays, axis=1)))
        self._gains = ((1.0, 0.0), (0.95, 3.0 / 255))  # the right camera a little darker, offset
        self._shape = (height, width)
        self._focal = float(calibration.K1[0, 0])

    def right_pose(self, R_left: np.ndarray, p_left: np.ndarray):
        """(R, p) of the right camera for a left pose, from the calibration (X_r = R X_l + T)."""
        R, T = np.asarray(self.calibration.R, float), np.asarray(self.calibration.T, float).ravel()
        return R_left @ R.T, p_left + R_left @ (-R.T @ T)

    def render(self, left_pose, right_pose) -> tuple[np.ndarray, np.ndarray]:
        """The two images for the camera poses (R: camera -> world, p: centre in the world)."""
        return tuple(self._image(k, *pose) for k, pose in enumerate((left_pose, right_pose)))

    def _image(self, camera: int, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        rays, vignetting, norm = self._rays[camera]
        d = rays @ np.asarray(R, np.float32).T
        if not (d[:, 2] > 1e-6).all() or not p[2] < self.depth_m:
            raise RovlibError("the photo floor's camera must look down at the bottom from above it")
        t = np.float32(self.depth_m - p[2]) / d[:, 2]
        # positions relative to the camera in float32; its own position added in float64
        north, east = p[0] + (t * d[:, 0]).astype(np.float64), p[1] + (t * d[:, 1]).astype(np.float64)
        length = t * norm
        footprint = float(np.median(length)) / self._focal  # metres of bottom per pixel
        level = min(LEVELS - 1.0, max(0.0, math.log2(footprint / (1.5 * TEXEL_M)) + 1.0))
        low = int(math.floor(level))
        albedo = self._sample(low, north, east)
        if level > low and low + 1 < LEVELS:
            w = level - low
            albedo = (1 - w) * albedo + w * self._sample(low + 1, north, east)
        water = self.water
        transmission = np.exp(-water.attenuation * length)
        radiance = (albedo * water.light * vignetting * transmission
                    + water.veil * (1 - transmission)).reshape(self._shape).astype(np.float32)
        if water.blur_px > 0:
            radiance = cv2.GaussianBlur(radiance, (0, 0), water.blur_px)
        gain, offset = self._gains[camera]
        noise = self._rng.normal(0.0, water.noise_dn / 255, radiance.shape).astype(np.float32)
        return np.clip(np.rint((gain * radiance + offset + noise) * 255), 0, 255).astype(np.uint8)

    def _sample(self, level: int, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        texture = self.floor[level]
        size = texture.shape[0]
        texel = TEXEL_M * 2 ** level
        # texel centres at whole numbers on every level (cv2.pyrDown centres texel j at 2j of the
        # level below); wrapped into the period before float32 (precision)
        rows = np.mod(north / texel, size).astype(np.float32)
        cols = np.mod(east / texel, size).astype(np.float32)
        out = cv2.remap(texture, cols.reshape(self._shape), rows.reshape(self._shape),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        return out.ravel()
