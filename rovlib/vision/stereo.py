"""Stereo correspondence by block matching along the rectified row; triangulation (§2.3.3-2.3.4).

The model (paper §2.3.3-2.3.4). After rectification (``rovlib.calibration.rectification``) the rig is canonical:
both rectified cameras share f, cx, cy, their optical axes are parallel, and a bottom point seen at
(x, y) in the left image is seen at (x - d, y) in the right one, d >= 0 (the counterpart "moves to
the left"). ORB features are detected in the rectified LEFT image only; for each, a window x window
template around it is slid along the same row of the rectified RIGHT image over the disparities
d_min..d_max, and the best integer disparity is refined to sub-pixel by a parabola through the
cost at d - 1, d, d + 1. Triangulation is eq. (6), Z = b f / d, with X = (x - cx) Z / f and
Y = (y - cy) Z / f in the rectified left camera frame (OpenCV axes). With ``cv2.stereoRectify(...,
CALIB_ZERO_DISPARITY)`` f = P1[0,0], cx = P1[0,2], cy = P1[1,2], b = -P2[0,3] / P2[0,0]
(``rectified_parameters``).

The three scores the paper tested, as OpenCV's ``matchTemplate`` defines them for a template T and
the image window I under it (sums over the window; T' = T - mean T, I' = I - mean I):

    sqdiff  TM_SQDIFF_NORMED  R = sum (T - I)^2 / sqrt(sum T^2 sum I^2)   best 0  (paper's [64])
    ccorr   TM_CCORR_NORMED   R = sum T I / sqrt(sum T^2 sum I^2)         best 1  ([66])
    ccoeff  TM_CCOEFF_NORMED  R = sum T' I' / sqrt(sum T'^2 sum I'^2)     best 1  ([67])

([66] Khalil & Ibrahim 2015, normalised cross-correlation; [67] Mahmood & Khan, IEEE TIP 2012,
correlation coefficient.) The paper found sqdiff fastest but unreliable in low-texture underwater
scenes, ccorr a little slower and more reliable, and ccoeff (zero-mean NCC) the most accurate, and
chose it. Why: sqdiff and ccorr are dominated by the windows' mean brightness (a window of mean
110 and contrast 10 DN scores ccorr ~ 0.99 against almost anything as bright), so in low texture
their score curves are nearly flat and noise picks the optimum; ccoeff removes the mean and divides
by the contrast, so its curve keeps its shape. Likewise between cameras whose exposures differ
(I = a T + c): ccoeff is invariant to gain a and offset c, ccorr to gain only, sqdiff to neither.

Rejection. Every point gets a reason (``REASONS``); only ``ok`` points are ``valid``. In order of
precedence, comparisons are made on a *cost* c that is 0 for a perfect match (c = R for sqdiff,
c = 1 - R for ccorr and ccoeff):

- ``border``: the template leaves the left image, or fewer than 3 disparities of the range put the
  right window inside the right image (no best with two neighbours is possible).
- ``flat_texture``: the template's standard deviation is below ``min_std`` (default
  ``MIN_TEMPLATE_STD`` = 3 DN). Sensor noise alone is about 2 DN (the simulated pool camera; typical
  8-bit cameras), so a flatter template holds no structure to match, and the normalised scores
  divide by its norm (OpenCV returns 1 for a constant template with ccoeff, whatever the window).
- ``weak``: the best cost is above ``MAX_COST[method]``, i.e. scores ccoeff < 0.80, ccorr < 0.99,
  sqdiff > 0.02. Chosen on the evidence of tests/test_stereo.py (15 px windows): on the real
  Middlebury Aloe pair correct matches (within 1 px) have ccoeff cost median 0.03 / 90th
  percentile 0.13-0.2, wrong ones median 0.26-0.33; on rendered pool-floor pairs correct matches
  stay below 0.12. For ccorr the same populations sit at 0.001 / 0.003-0.007 against 0.008-0.012,
  for sqdiff at 0.002 / 0.009-0.016 against 0.023-0.029. Their scale is set by the windows'
  brightness and contrast (1 - ccorr ~ (1 - ccoeff) s^2 / (m^2 + s^2) for mean m and deviation s;
  sqdiff ~ 2 (1 - ccorr)), so one fixed limit is too tight for one scene and too loose for the
  next: the paper's finding that they are less reliable in low texture.
- ``edge_of_range``: the best integer disparity is the first or last searched: its true optimum may
  lie outside the range, and the parabola has no neighbour on one side.
- ``ambiguous``: another local minimum of the cost curve at least ``min_separation`` (3) px from
  the best has (c_second + e) * ``ratio`` <= c_best + e, ratio = ``AMBIGUITY_RATIO`` = 0.8: the
  match is not distinct (repeating texture, periodic stripes, a row of similar stones). This is
  Lowe's ratio test (IJCV 2004; 0.8 as there and as ``rovlib.vision.features.LOWE_RATIO``) on costs; as a
  ratio it hardly depends on the contrast, so it treats the three scores alike. e =
  ``NOISE_COST[method]`` is the cost sensor noise alone gives a perfect match (two copies of a
  template of contrast s with noise sigma: 1 - ccoeff ~ sigma^2 / s^2, 0.01 for 1-2 DN of noise on
  10-20 DN of contrast; sqdiff ~ 2 sigma^2 / (m^2 + s^2) ~ 0.001 and ccorr half that at a mean
  m ~ 100): without it, the near-perfect minima of a periodic pattern would be told apart by their
  noise. The separation keeps the shoulder of the best peak (a few px wide after blur) out of it.
- ``non_positive``: the refined disparity is <= 0 (a range reaching below 0 was given): no finite Z.
- ``inconsistent`` (only with ``cross_check=True``): the best right window, matched back along the
  row of the left image over the same range, lands more than 1 px from the point. This catches a
  point whose true counterpart is outside the right image (x < d, or beyond a clipped range) that
  found a distinct look-alike instead; ccoeff, being invariant to brightness, accepts such
  look-alikes more readily than sqdiff and ccorr. Not in the paper; it about doubles the time.

Invalid points have NaN disparity; valid points always have a finite disparity > 0 and a finite
score. ``match`` never raises for what is in the images (black, saturated, noise, tiny, constant),
only for malformed arguments, with a RovlibError naming the argument.

Cost: one ``cv2.matchTemplate`` per point on a window-high strip of the right image, the rest
vectorised; the work grows with the searched range. Restrict it with ``disparity_range`` from the
expected distance (the previous frame's distance estimate gives a tight one) rather than search the
whole row (d from 0 to x, the paper's configuration). ``benchmarks/stereo_matching.py`` measures
(splitting the points over two Python threads gained at most ~15 % for the whole row and lost
time for short ranges on a 2-core machine, so it is not offered).

References: OpenCV ``cv::matchTemplate`` (TemplateMatchModes formulas); S. Hożyń & B. Żak,
Remote Sens. 13(24) 5075, 2021, §2.3.3-2.3.4, eq. (6); D. G. Lowe, "Distinctive image features from
scale-invariant keypoints", IJCV 60(2), 2004 (ratio test); sub-pixel refinement by a parabola
through the cost, as surveyed by D. Scharstein & R. Szeliski, "A taxonomy and evaluation of dense
two-frame stereo correspondence algorithms", IJCV 47, 2002 (its pixel-locking bias: M. Shimizu &
M. Okutomi, "Sub-pixel estimation error cancellation on area-based matching", IJCV 63(3), 2005).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rovlib.core.errors import RovlibError, as_finite, require_non_negative, require_positive
from rovlib.core.images import check_image

METHODS: dict[str, int] = {
    "sqdiff": cv2.TM_SQDIFF_NORMED,
    "ccorr": cv2.TM_CCORR_NORMED,
    "ccoeff": cv2.TM_CCOEFF_NORMED,
}

#: Reason codes of ``StereoMatches.reason``: ``REASONS[code]`` is the name.
REASONS = ("ok", "border", "flat_texture", "weak", "edge_of_range", "ambiguous", "inconsistent",
           "non_positive")
(OK, BORDER, FLAT_TEXTURE, WEAK, EDGE_OF_RANGE, AMBIGUOUS, INCONSISTENT,
 NON_POSITIVE) = range(len(REASONS))

DEFAULT_WINDOW = 15        # px, odd; 11 let ccoeff accept look-alikes on the pool floor at 0.25 m
MIN_TEMPLATE_STD = 3.0     # DN; above the ~2 DN sensor noise (module docstring)
#: Largest accepted cost of the best match, per method (cost: sqdiff R, else 1 - R).
MAX_COST = {"sqdiff": 0.02, "ccorr": 0.01, "ccoeff": 0.20}
AMBIGUITY_RATIO = 0.8      # best cost >= ratio x second-best cost: not distinct (Lowe's 0.8)
#: Cost that sensor noise alone gives a perfect match, added to both costs of the ratio test.
NOISE_COST = {"sqdiff": 0.001, "ccorr": 0.0005, "ccoeff": 0.01}
MIN_SEPARATION = 3         # px between the best and a competing minimum of the cost curve
RANGE_PAD_PX = 2           # disparity_range: extra px each side so the peak is never the edge


@dataclass(frozen=True, eq=False)
class StereoMatches:
    """The counterparts of N left-image points in the right image, one entry per point.

    ``disparity`` (px, float64; NaN where not valid), ``score`` (the method's own score of the best
    integer match: lower is better for sqdiff, higher for ccorr and ccoeff; NaN where no search was
    made: ``border``, ``flat_texture``), ``valid`` (bool), ``reason`` (int8 index into ``REASONS``).
    The arrays are read-only.
    """

    method: str
    disparity: np.ndarray
    score: np.ndarray
    valid: np.ndarray
    reason: np.ndarray

    def __len__(self) -> int:
        return int(self.valid.size)

    @property
    def reason_names(self) -> list[str]:
        """Each point's reason as its name."""
        return [REASONS[int(code)] for code in self.reason]

    def counts(self) -> dict[str, int]:
        """How many points have each reason (every reason listed, zeros included)."""
        counted = np.bincount(self.reason.astype(np.intp), minlength=len(REASONS))
        return {name: int(n) for name, n in zip(REASONS, counted)}


def method_code(method: str) -> int:
    """OpenCV's template-matching mode of a method name; a RovlibError lists the known names."""
    try:
        return METHODS[method]
    except (KeyError, TypeError):
        raise RovlibError(f"unknown block-matching method {method!r}; known: "
                          f"{', '.join(METHODS)}") from None


def rectified_parameters(calibration) -> tuple[float, float, float, float]:
    """(f, cx, cy, baseline) of the canonical rig: P1[0,0], P1[0,2], P1[1,2], -P2[0,3] / P2[0,0]."""
    P1 = np.asarray(calibration.P1, float)
    P2 = np.asarray(calibration.P2, float)
    f, cx, cy = float(P1[0, 0]), float(P1[0, 2]), float(P1[1, 2])
    baseline = -float(P2[0, 3]) / float(P2[0, 0])
    require_positive("rectified focal length P1[0,0]", f)
    require_positive("rectified baseline -P2[0,3]/P2[0,0]", baseline)
    return f, as_finite("cx", cx), as_finite("cy", cy), baseline


def disparity_range(f_px: float, baseline_m: float, distance_range_m, margin: float = 0.1
                    ) -> tuple[int, int]:
    """Integer disparities (d_min, d_max) that cover bottom distances ``distance_range_m`` (Z_min,
    Z_max, metres) by d = b f / Z, widened by ``margin`` (relative, on distance) and by
    ``RANGE_PAD_PX`` px each side so that a true match at the end of the range is not rejected as
    ``edge_of_range``. ``Z_max = inf`` reaches down to d = 0. ``match(disparity_range=None)``
    searches the whole row instead (d from 0 to x).
    """
    f = require_positive("f_px", f_px)
    b = require_positive("baseline_m", baseline_m)
    m = require_non_negative("margin", margin)
    try:
        z_min, z_max = (float(v) for v in distance_range_m)
    except (TypeError, ValueError):
        raise RovlibError(f"distance_range_m must be two distances (near, far) in metres, got "
                          f"{distance_range_m!r}") from None
    if not (math.isfinite(z_min) and z_min > 0) or math.isnan(z_max) or z_max < z_min:
        raise RovlibError(f"distance_range_m must be 0 < near <= far, got {distance_range_m!r}")
    d_max = math.ceil(b * f / (z_min / (1 + m))) + RANGE_PAD_PX
    d_min = max(0, math.floor(b * f / (z_max * (1 + m))) - RANGE_PAD_PX)
    return int(d_min), int(d_max)


def match(left_rect: np.ndarray, right_rect: np.ndarray, points, method: str = "ccoeff",
          disparity_range=None, window: int = DEFAULT_WINDOW, score_threshold: float | None = None,
          ratio: float = AMBIGUITY_RATIO, min_separation: int = MIN_SEPARATION,
          min_std: float = MIN_TEMPLATE_STD, cross_check: bool = False) -> StereoMatches:
    """Find each left point's counterpart on the same row of the right image (module docstring).

    ``left_rect``, ``right_rect``: rectified 8-bit grey images of one size. ``points``: N x 2 pixel
    positions (x, y) in the left image (e.g. ``Features.points``); each is matched at its nearest
    pixel. ``disparity_range``: (d_min, d_max) in px, e.g. from ``disparity_range()``, or an
    N x 2 array of one such range per point (a refinement about a guess); None searches the whole
    row (0 <= d <= x). ``window``: odd template side >= 3. ``score_threshold``: the
    weakest accepted best score in the method's own units (a maximum for sqdiff, a minimum for ccorr
    and ccoeff); default from ``MAX_COST``. ``ratio``, ``min_separation``, ``min_std``: the
    ambiguity and flat-texture rules. ``cross_check``: also match each accepted right window back
    into the left image (``inconsistent`` unless it lands within 1 px of the point; off by default,
    as in the paper; about doubles the time).
    """
    code = method_code(method)
    left = _grey(left_rect, "left_rect")
    right = _grey(right_rect, "right_rect")
    if left.shape != right.shape:
        raise RovlibError(f"left_rect is {left.shape[1]}x{left.shape[0]} but right_rect is "
                          f"{right.shape[1]}x{right.shape[0]}: they must be the same size")
    pts = _points(points)
    window = _window(window)
    max_cost = _max_cost(method, score_threshold)
    ratio = as_finite("ratio", ratio)
    if not 0 < ratio <= 1:
        raise RovlibError(f"ratio must be within (0, 1], got {ratio!r}")
    min_separation = _whole("min_separation", min_separation, 1)
    min_std = require_non_negative("min_std", min_std)
    if not isinstance(cross_check, (bool, np.bool_)):
        raise RovlibError(f"cross_check must be True or False, got {cross_check!r}")
    n = len(pts)
    d_range = _range(disparity_range, n)
    height, width = left.shape
    half = window // 2
    reason = np.full(n, OK, np.int8)
    disparity = np.full(n, np.nan)
    score = np.full(n, np.nan)

    # Nearest pixel, decided in floating point so that absurd coordinates cannot overflow an int.
    xf, yf = np.floor(pts[:, 0] + 0.5), np.floor(pts[:, 1] + 0.5)
    inside = (xf >= half) & (xf <= width - 1 - half) & (yf >= half) & (yf <= height - 1 - half)
    xi = np.where(inside, xf, 0).astype(np.int64)
    yi = np.where(inside, yf, 0).astype(np.int64)
    # Disparities for which the right window lies inside the right image: half <= x - d <= W-1-half.
    lo = xi - (width - 1 - half)
    hi = xi - half
    if d_range is None:
        lo = np.maximum(lo, 0)
    else:
        lo = np.maximum(lo, d_range[0])
        hi = np.minimum(hi, d_range[1])
        if isinstance(d_range[0], np.ndarray):  # per point: the back search is not limited
            d_range = None
    inside &= hi - lo >= 2
    reason[~inside] = BORDER
    if not inside.any():
        return _result(method, disparity, score, reason)

    idx = np.flatnonzero(inside)
    stds = _template_std(left, xi[idx], yi[idx], half)
    flat = ~(stds >= min_std)
    reason[idx[flat]] = FLAT_TEXTURE
    idx = idx[~flat]
    if idx.size == 0:
        return _result(method, disparity, score, reason)

    lo_i, hi_i = lo[idx], hi[idx]
    length = hi_i - lo_i + 1
    costs = np.zeros((idx.size, int(length.max())))
    _search(left, right, xi[idx], yi[idx], lo_i, hi_i, half, code, costs)
    if method != "sqdiff":
        costs = 1.0 - costs
    costs[~np.isfinite(costs)] = np.inf  # OpenCV's NaN, if ever: never a best, never accepted
    np.maximum(costs, 0.0, out=costs)  # float32 rounding can dip a hair below a perfect 0
    costs[np.arange(costs.shape[1])[None, :] >= length[:, None]] = np.inf  # beyond each range

    rows = np.arange(idx.size)
    best = np.argmin(costs, axis=1)
    c0 = costs[rows, best]
    # Local minima of each cost curve (outside the curve counts as +inf), away from the best.
    padded = np.pad(costs, ((0, 0), (1, 1)), constant_values=np.inf)
    minima = (costs <= padded[:, :-2]) & (costs <= padded[:, 2:]) & np.isfinite(costs)
    far = np.abs(np.arange(costs.shape[1])[None, :] - best[:, None]) >= min_separation
    second = np.min(np.where(minima & far, costs, np.inf), axis=1)
    # Parabola through the best and its neighbours (defined only where both exist).
    edge = (best == 0) | (best == length - 1)
    left_c = costs[rows, np.clip(best - 1, 0, None)]
    right_c = costs[rows, np.clip(best + 1, None, costs.shape[1] - 1)]
    curvature = left_c - 2 * c0 + right_c
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(~edge & (curvature > 0), 0.5 * (left_c - right_c) / curvature, 0.0)
    offset = np.clip(np.nan_to_num(offset, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5)
    d = lo_i + best + offset

    floor = NOISE_COST[method]
    code_i = _precedence(strong=c0 <= max_cost, edge=edge,
                         distinct=(second + floor) * ratio > c0 + floor, positive=d > 0)
    if cross_check:
        check = np.flatnonzero(code_i == OK)
        d_int = (lo_i + best)[check]
        back = _back_search(left, right, xi[idx][check] - d_int, yi[idx][check], d_range, half,
                            code)
        code_i[check[np.abs(back - d_int) > 1]] = INCONSISTENT
    reason[idx] = code_i
    raw = c0 if method == "sqdiff" else 1.0 - c0
    score[idx] = np.where(np.isfinite(c0), raw, np.nan)  # no finite score anywhere: NaN
    good = code_i == OK
    disparity[idx[good]] = d[good]
    return _result(method, disparity, score, reason)


def triangulate(points, disparity, f: float, cx: float, cy: float, baseline: float) -> np.ndarray:
    """N x 3 points (X, Y, Z) in the rectified left camera frame (OpenCV axes, metres), eq. (6).

    Z = b f / d, X = (x - cx) Z / f, Y = (y - cy) Z / f. Rows whose disparity is NaN, infinite or
    <= 0 (invalid matches) are NaN: such a point has no finite position, and a NaN row cannot be
    mistaken for a measurement (drop them with ``np.isfinite(P).all(axis=1)``).
    """
    pts = _points(points)
    try:
        d = np.asarray(disparity, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise RovlibError("disparity must be a sequence of numbers") from None
    if d.size != len(pts):
        raise RovlibError(f"disparity has {d.size} values for {len(pts)} points")
    f = require_positive("f", f)
    b = require_positive("baseline", baseline)
    cx, cy = as_finite("cx", cx), as_finite("cy", cy)
    ok = np.isfinite(d) & (d > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(ok, b * f / np.where(ok, d, 1.0), np.nan)
    out = np.column_stack([(pts[:, 0] - cx) * z / f, (pts[:, 1] - cy) * z / f, z])
    out[~ok] = np.nan
    return out


# --- the search ----------------------------------------------------------------------------------

def _search(left, right, xs, ys, lo, hi, half, code, costs) -> None:
    """Fill costs[k, :hi-lo+1] with the raw scores for d = lo..hi of point k (ascending d)."""
    for k in range(len(xs)):
        x, y, d0, d1 = int(xs[k]), int(ys[k]), int(lo[k]), int(hi[k])
        template = left[y - half:y + half + 1, x - half:x + half + 1]
        strip = right[y - half:y + half + 1, x - d1 - half:x - d0 + half + 1]
        # result column j is the right window centred at x - d1 + j, i.e. d = d1 - j
        costs[k, :d1 - d0 + 1] = cv2.matchTemplate(strip, template, code)[0, ::-1]


def _back_search(left, right, xr, ys, d_range, half, code) -> np.ndarray:
    """Best integer disparity of each right window (centre xr, ys) searched in the left image."""
    width = left.shape[1]
    lo = np.maximum(half - xr, 0 if d_range is None else d_range[0])
    hi = width - 1 - half - xr
    if d_range is not None:
        hi = np.minimum(hi, d_range[1])
    best = np.zeros(len(xr), np.int64)
    for k in range(len(xr)):
        x, y, d0, d1 = int(xr[k]), int(ys[k]), int(lo[k]), int(hi[k])
        template = right[y - half:y + half + 1, x - half:x + half + 1]
        strip = left[y - half:y + half + 1, x + d0 - half:x + d1 + half + 1]
        # result column j is the left window centred at x + d0 + j, i.e. d = d0 + j
        scores = cv2.matchTemplate(strip, template, code)[0]
        if code == cv2.TM_SQDIFF_NORMED:
            best[k] = d0 + int(np.argmin(np.nan_to_num(scores, nan=np.inf)))
        else:
            best[k] = d0 + int(np.argmax(np.nan_to_num(scores, nan=-np.inf)))
    return best


def _template_std(image, xs, ys, half) -> np.ndarray:
    """Standard deviation (DN) of each (2 half + 1)^2 template, all gathered at once."""
    offsets = np.arange(-half, half + 1)
    templates = image[ys[:, None, None] + offsets[None, :, None],
                      xs[:, None, None] + offsets[None, None, :]].astype(np.float32)
    return templates.reshape(len(xs), -1).std(axis=1)


def _precedence(strong, edge, distinct, positive) -> np.ndarray:
    """Reason codes, the later assignment winning: weak > edge_of_range > ambiguous > non_positive
    (``inconsistent`` is decided afterwards, among the points still ``ok``)."""
    code = np.full(strong.shape, OK, np.int8)
    code[~positive] = NON_POSITIVE
    code[~distinct] = AMBIGUOUS
    code[edge] = EDGE_OF_RANGE
    code[~strong] = WEAK
    return code


def _result(method, disparity, score, reason) -> StereoMatches:
    valid = reason == OK
    arrays = [disparity, score, valid, reason]
    for array in arrays:
        array.setflags(write=False)
    return StereoMatches(method, *arrays)


# --- argument checks -----------------------------------------------------------------------------

def _grey(image, name: str) -> np.ndarray:
    image = check_image(image, name)
    if image.ndim != 2:
        raise RovlibError(f"{name} must be grey (H x W), got shape {image.shape}")
    return np.ascontiguousarray(image)  # OpenCV refuses views with negative strides


def _points(points) -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise RovlibError("points must be an N x 2 array of pixel positions (x, y)") from None
    if pts.size == 0:
        return np.empty((0, 2))
    if pts.ndim == 3 and pts.shape[1] == 1:  # OpenCV's N x 1 x 2
        pts = pts[:, 0, :]
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise RovlibError(f"points must be an N x 2 array of pixel positions (x, y), got shape "
                          f"{pts.shape}")
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise RovlibError(f"points must be finite; point {bad} is {tuple(pts[bad])}")
    return pts


def _window(window) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 3 \
            or window % 2 == 0:
        raise RovlibError(f"window must be an odd whole number of pixels >= 3, got {window!r}")
    return int(window)


def _whole(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise RovlibError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    return int(value)


def _max_cost(method: str, threshold) -> float:
    if threshold is None:
        return MAX_COST[method]
    value = as_finite("score_threshold", threshold)
    if method == "sqdiff":
        if value < 0:
            raise RovlibError(f"score_threshold for sqdiff is the largest accepted score and "
                              f"must be >= 0, got {threshold!r}")
        return value
    if not -1 <= value <= 1:
        raise RovlibError(f"score_threshold for {method} is the smallest accepted score and must "
                          f"be within [-1, 1], got {threshold!r}")
    return 1.0 - value


def _range(disparity_range_, n: int | None = None):
    """(lo, hi) in whole px, or None; for an N x 2 array of per-point ranges, (lo, hi) arrays."""
    if disparity_range_ is None:
        return None
    if np.ndim(disparity_range_) == 2:
        ranges = np.asarray(disparity_range_, float)
        if ranges.shape != (n, 2) or not np.isfinite(ranges).all():
            raise RovlibError(f"per-point disparity ranges must be finite, one (d_min, d_max) "
                              f"per point ({n} x 2), got shape {ranges.shape}")
        limit = 1 << 40
        return (np.floor(ranges[:, 0]).clip(-limit, limit).astype(np.int64),
                np.ceil(ranges[:, 1]).clip(-limit, limit).astype(np.int64))
    try:
        lo, hi = (float(v) for v in disparity_range_)
    except (TypeError, ValueError):
        raise RovlibError(f"disparity_range must be (d_min, d_max) in px or None for the whole "
                          f"row, got {disparity_range_!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise RovlibError(f"disparity_range must be finite, got {disparity_range_!r}")
    lo_i, hi_i = math.floor(lo), math.ceil(hi)
    if hi_i - lo_i < 2:
        raise RovlibError(f"disparity_range must span at least 2 px (3 disparities, for the "
                          f"sub-pixel fit), got {disparity_range_!r}")
    limit = 1 << 40  # far beyond any image; keeps the integer arithmetic in int64
    return min(max(lo_i, -limit), limit), min(max(hi_i, -limit), limit)
