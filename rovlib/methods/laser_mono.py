"""Monocular visual odometry scaled by two parallel laser dots: the analogue of the paper's "SLAM
lasers" comparison method (paper §3, Tables 2–6), which pairs a single camera with two parallel laser
pointers whose dots on the bottom give the distance.

What it is: ``rovlib.methods.mono.MonoOdometry`` (one frame pair at a time, flat-bottom depth per
feature, the stereo method's robust interaction-matrix solver) whose unknown scale — the distance D
along the optical axis — comes from the two dots. Each laser is parallel to the left optical axis,
±s/2 along the camera's x axis, so its dot P = (±s/2, 0, Z) is seen at x = f X / Z (the pinhole
equation, the paper's eq. 1) on the row of the principal point: Z_i = f (s/2) / |x_i − c_x|. The dots
are found in the rectified, un-enhanced left image — bright (saturated, or the brightest things in
murky water), round, on the row of the real optical axis, one each side of it, of sizes that agree
with their depths: threshold and connected components in a band of rows, then a sub-pixel circle
fitted to the part of each blob's edge that does not touch bright texture (``_disc_core``) — and
their rectified pixels are rotated back into the real left camera (R1ᵀ), where eq. 1 holds
exactly. Z along a row of a plane is affine in X, so D = (Z_1 + Z_2)/2 is the distance on the
optical axis for any tilt or roll of a flat bottom. A frame is refused, with the
reason, when the pair is not found or is implausible (D outside 0.1–3 m, Z_1 and Z_2 more than 30 %
apart). ``_mask`` blanks a disc around each dot so that the dots, which move with the camera, never
become features.

What it is not: ORB-SLAM (Mur-Artal & Tardós 2017) or any SLAM — no map, no keyframes, no loop
closure, no bundle adjustment; nor does it use the dots for anything but D (not, for example, to fit
the bottom's slope). Per-feature depth assumes a flat horizontal bottom at the IMU's roll and pitch;
the lasers are assumed exactly parallel to the axis and their spacing known (a real rig calibrates
both: a tilt of the beams by ε rad biases Z_i by about Z_i² ε / (s/2)).

References: S. Hożyń & B. Żak, "Stereo Vision System for Vision-Based Control of Inspection-Class
ROVs", Remote Sensing 13(24), 5075, 2021, eq. (1) and §3; G. C. Karras, S. G. Loizou & K. J.
Kyriakopoulos, "A visual-servoing scheme for semi-autonomous operation of an underwater robotic
vehicle using an IMU and a laser vision system", IEEE ICRA 2010, pp. 5262–5267 (the paper's ref.
[37]: laser dots for distance with a single camera on an ROV); I. Kåsa, "A circle fitting procedure
and its error analysis", IEEE Trans. Instrum. Meas. 25(1), 1976.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import cv2
import numpy as np

from rovlib.core import config
from rovlib.methods.mono import MonoOdometry
from rovlib.core.errors import RovlibError, require_positive
from rovlib.vision.pipeline import DESCRIPTOR, PipelineConfig

DISTANCE_RANGE_M = (0.1, 3.0)
MAX_DEPTH_DIFFERENCE = 0.30  # |Z1 - Z2| / mean: a steeper bottom than ~15° across 10 cm is no plane
THRESHOLD = 250  # the dots saturate; so may bright texture, which the shape and row tests reject
RELATIVE_THRESHOLD = 0.85  # of the band's brightest pixel, if below ``threshold``
BAND_FRACTION = 0.1  # rows searched: +-10 % of the height about the row of the real optical axis
ROW_TOLERANCE_PX = 2.0  # a dot's centre off the axis row, in the real camera's pixels (found: < 1 px)
MIN_AREA_PX = 3
MAX_SIZE_RATIO = 1.15  # of the dots' radius x depth: equal spots give equal values; a dot merged with
# bright texture looks bigger (this refuses ~3 % of pool frames and a 2.6 % distance error)
MIN_FILL = 0.5  # blob area / its bounding box (a disc: pi/4)
MAX_ASPECT = 2.0
PROBE_FRACTION = 0.5  # the ground is looked at 1 px + this fraction of a dot's radius outside it
MIN_CLEAN_EDGE = 0.5  # fraction of a dot's edge that must be clean for a fit
MIN_FIT_AREA_PX = 30  # smaller dots (far away) keep their centroid
FIT_ROUNDS = 3
FIT_TOLERANCE_PX = 1.0  # edge pixels farther off the fitted circle are not the dot's
MASK_MARGIN_PX = 16  # ORB's patch radius at full resolution: no descriptor may cover a dot


@dataclass(frozen=True)
class Dots:
    """The two laser dots of one frame: rectified pixels (2 x 2, left dot first), depths Z_i (m),
    blob radii (px), the axis distance D (m), and whether they passed the checks (else why not)."""

    pixels: np.ndarray
    depths: np.ndarray
    radii_px: np.ndarray
    distance_m: float
    ok: bool
    reason: str


_NONE = Dots(np.empty((0, 2)), np.empty(0), np.empty(0), 0.0, False, "")


class LaserMonoOdometry(MonoOdometry):
    """``MonoOdometry`` whose distance (and so scale) comes from two laser dots ``separation_m``
    apart (module docstring). ``threshold`` is the grey level above which a pixel can be a dot."""

    def __init__(self, calibration, settings: PipelineConfig = DESCRIPTOR,
                 rate_hz: float = config.FRAME_RATE_HZ, tilt_rad: float = 0.0,
                 separation_m: float = 0.10, threshold: int = THRESHOLD):
        super().__init__(calibration, settings, rate_hz, tilt_rad)
        self.separation_m = require_positive("separation_m", separation_m)
        if not 0 < threshold < 256:
            raise RovlibError(f"threshold must be a grey level within 1-255, got {threshold!r}")
        self.threshold = int(threshold)
        self.dots = _NONE
        # The real camera's row through the optical axis (y = 0) in the rectified image, a line.
        height = int(calibration.image_size[1])
        x = np.array([-0.5, 0.0, 0.5])
        rays = self.R1 @ np.vstack([x, np.zeros(3), np.ones(3)])
        rows = self.cy + self.f * rays[1] / rays[2]
        self._axis_line = np.polyfit(self.cx + self.f * rays[0] / rays[2], rows, 1)
        margin = max(8, int(BAND_FRACTION * height))
        self._band = (max(0, int(rows.min()) - margin), min(height, int(np.ceil(rows.max())) + margin))

    def reset(self) -> None:
        super().reset()
        self.dots = _NONE

    def find_dots(self, gray: np.ndarray) -> Dots:
        """The laser dots in a rectified, un-enhanced grey left image (see the module docstring)."""
        top, bottom = self._band
        band = gray[top:bottom]
        # Saturated dots, or in murky water where they are not, the brightest things on the row.
        threshold = min(self.threshold, RELATIVE_THRESHOLD * int(band.max()))
        count, labels, stats, centres = cv2.connectedComponentsWithStats(
            (band >= max(threshold, 1)).view(np.uint8), connectivity=8)
        # Ground beside a saturated dot brighter than halfway from the frame's mean to the
        # threshold may be texture near saturation, which moves the dot's edge. Unsaturated dots
        # (murky water, relative threshold) are the brightest things about: no such texture.
        clean_level = 0.5 * (threshold + cv2.mean(band)[0]) if threshold >= self.threshold \
            else np.inf
        x0s, y0s, ws, hs, areas = stats.T
        axis_rows = np.polyval(self._axis_line, x0s + 0.5 * ws) - top
        near = (areas >= MIN_AREA_PX) & (y0s - 2 <= axis_rows) & (axis_rows <= y0s + hs + 1)
        near[0] = False  # the background
        candidates = []
        for k in np.flatnonzero(near):  # not specks, and on the axis row
            x0, y0, w, h, area = stats[k]
            probe = 1.0 + PROBE_FRACTION * np.sqrt(area / np.pi)
            m = int(np.ceil(probe)) + 1
            if x0 < m or y0 < m or x0 + w + m > band.shape[1] or y0 + h + m > band.shape[0]:
                continue  # too near the image's edge to see the dot's edge
            blob = _disc_core(labels[y0:y0 + h, x0:x0 + w] == k,
                              band[y0 - m:y0 + h + m, x0 - m:x0 + w + m], clean_level,
                              probe)
            if blob is None:
                continue  # not round: texture
            u, v, radius = blob[0] + x0, blob[1] + y0 + top, blob[2]
            ray = self.R1.T @ np.array([(u - self.cx) / self.f, (v - self.cy) / self.f, 1.0])
            x, y = ray[0] / ray[2], ray[1] / ray[2]
            if abs(y) * self.f <= ROW_TOLERANCE_PX and x != 0:
                candidates.append((x, y, u, v, radius))
        lefts = [c for c in candidates if c[0] < 0]
        rights = [c for c in candidates if c[0] > 0]
        if not lefts or not rights:
            found = "no laser dot" if not candidates else "a laser dot on one side only"
            return Dots(np.empty((0, 2)), np.empty(0), np.empty(0), 0.0, False,
                        f"{found} found near the axis row")
        half = 0.5 * self.separation_m
        best = None
        for a in lefts:
            for b in rights:
                depths = np.array([half / -a[0], half / b[0]])  # eq. (1): Z = f X / x
                sizes = (a[4] * depths[0], b[4] * depths[1])  # a spot's image shrinks as 1/Z
                if max(sizes) > MAX_SIZE_RATIO * min(sizes):
                    continue  # a speck of texture with the other dot
                spread = abs(depths[0] - depths[1]) / depths.mean()
                score = spread + abs(a[1] - b[1]) * self.f / ROW_TOLERANCE_PX
                if best is None or score < best[0]:
                    best = (score, a, b, depths, spread)
        if best is None:
            return Dots(np.empty((0, 2)), np.empty(0), np.empty(0), 0.0, False,
                        "no two blobs near the axis row are alike enough to be the laser dots")
        _, a, b, depths, spread = best
        distance = float(depths.mean())  # Z is affine along the row of a plane: exact at X = 0
        dots = Dots(np.array([[a[2], a[3]], [b[2], b[3]]]), depths, np.array([a[4], b[4]]),
                    distance, False, "")
        lo, hi = DISTANCE_RANGE_M
        if not lo <= distance <= hi:
            return _replace(dots, f"laser dots give {distance:.3g} m, outside {lo:g}-{hi:g} m")
        if spread > MAX_DEPTH_DIFFERENCE:
            return _replace(dots, f"laser dot depths {depths[0]:.3g} and {depths[1]:.3g} m differ "
                                  f"by {100 * spread:.0f} % (> {100 * MAX_DEPTH_DIFFERENCE:.0f} %)")
        return Dots(dots.pixels, depths, dots.radii_px, distance, True, "ok")

    def _mask(self, gray: np.ndarray) -> np.ndarray | None:
        """Find this frame's dots (kept for ``_scale``) and blank a disc around each."""
        self.dots = self.find_dots(gray)
        if not len(self.dots.pixels):
            return None
        mask = np.full(gray.shape, 255, np.uint8)
        for (u, v), radius in zip(self.dots.pixels, self.dots.radii_px):
            cv2.circle(mask, (int(round(u)), int(round(v))),
                       int(np.ceil(2 * radius)) + MASK_MARGIN_PX, 0, -1)
        return mask

    def _scale(self, gray: np.ndarray, unit_twist: np.ndarray, valid: bool):
        dots = self.dots  # found by _mask on this same image
        return dots.distance_m, dots.ok, dots.reason


def _disc_core(blob: np.ndarray, grey: np.ndarray, clean_level: float, probe: float):
    """(u, v, radius) of the round core of a bright blob, or None if it has none.

    ``blob`` is a boolean crop, ``grey`` the image around it with a margin of ceil(``probe``) + 1
    pixels. Bright texture touching a dot merges with it above the threshold, or pushes its edge
    out where the dot's skirt lies on it. So an opening by a disc of 0.7 times the blob's inscribed
    radius first cuts off what is thinner than the dot; then a circle is fitted (algebraically,
    Kåsa 1976, refitted without the edge pixels off it) to the clean edge: edge pixels whose ground
    ``probe`` pixels farther out (the probe grows with the dot, as its bright skirt does) is darker
    than ``clean_level``. A blob too small for a fit keeps its centroid if all its edge is clean.
    """
    margin = int(np.ceil(probe)) + 1
    core = np.pad(blob, margin).view(np.uint8)
    inscribed = cv2.distanceTransform(core, cv2.DIST_L2, 3)
    radius_in = float(inscribed.max())
    if radius_in >= 2.5:
        rho = int(0.7 * radius_in)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rho + 1, 2 * rho + 1))
        pieces = cv2.connectedComponents(cv2.morphologyEx(core, cv2.MORPH_OPEN, kernel),
                                         connectivity=8)[1]
        label = pieces[np.unravel_index(int(np.argmax(inscribed)), inscribed.shape)]
        if label == 0:
            return None
        core = (pieces == label).view(np.uint8)
    ys, xs = np.nonzero(core)
    area = len(xs)
    w, h = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    if area < MIN_AREA_PX or area < MIN_FILL * w * h or max(w, h) > MAX_ASPECT * min(w, h):
        return None
    u, v = xs.mean(), ys.mean()
    ey, ex = np.nonzero(core & ~cv2.erode(core, np.ones((3, 3), np.uint8)).view(np.uint8))
    dx, dy = ex - u, ey - v
    norm = np.maximum(np.hypot(dx, dy), 1e-9)
    qx = np.clip(np.rint(ex + probe * dx / norm).astype(int), 0, grey.shape[1] - 1)
    qy = np.clip(np.rint(ey + probe * dy / norm).astype(int), 0, grey.shape[0] - 1)
    ground = grey[qy, qx].astype(float)
    clean = ground < clean_level
    if area < MIN_FIT_AREA_PX:
        return (u - margin, v - margin, float(np.sqrt(area / np.pi))) if clean.all() else None
    if clean.mean() < MIN_CLEAN_EDGE or clean.sum() < 8:
        return None  # the dot lies on or beside saturated texture: its edge cannot be trusted
    # A circle through the clean edge (algebraic fit, Kasa 1976), refitted without the edge
    # pixels off it: what is left of texture merged with the dot is not on the dot's circle.
    x, y = ex[clean].astype(float), ey[clean].astype(float)
    keep = np.ones(len(x), bool)
    for _ in range(FIT_ROUNDS):
        if keep.sum() < 8:
            return None
        A = np.column_stack([x[keep], y[keep], np.ones(keep.sum())])
        try:  # normal equations: three unknowns, well conditioned for an arc of a few pixels
            D, E, F = np.linalg.solve(A.T @ A, A.T @ -(x[keep] ** 2 + y[keep] ** 2))
        except np.linalg.LinAlgError:
            return None
        cu, cv_ = -D / 2, -E / 2
        radius = math.sqrt(max(cu * cu + cv_ * cv_ - F, 0.0))
        off = np.abs(np.hypot(x - cu, y - cv_) - radius)
        keep = off < max(FIT_TOLERANCE_PX, 3 * 1.4826 * float(np.median(off[keep])))
    if keep.mean() < MIN_CLEAN_EDGE:
        return None  # most of the edge is not on one circle: not a clean dot
    if not 0.7 < radius / math.sqrt(area / math.pi) < 1.4 or math.hypot(cu - u, cv_ - v) > radius:
        return None
    return cu - margin, cv_ - margin, radius


def _replace(dots: Dots, reason: str) -> Dots:
    return Dots(dots.pixels, dots.depths, dots.radii_px, dots.distance_m, False, reason)
