"""Feature tracking for the vision pipeline's ``klt`` front end (``rovlib.vision.pipeline``).

The paper (§2.4, Fig. 1) re-detects ORB features in every left image, matches them to the previous
frame by descriptor and finds each one's stereo counterpart by template matching along the
rectified row (§2.3.3). Between two frames 0.2 s apart the image moves by tens of pixels at most,
so the same correspondences can be found far more cheaply by following the points themselves:

- Temporal: the previous frame's points are tracked into the new left image by pyramidal
  Lucas–Kanade (B. D. Lucas & T. Kanade, "An iterative image registration technique with an
  application to stereo vision", IJCAI 1981; coarse-to-fine as in J.-Y. Bouguet, "Pyramidal
  implementation of the Lucas Kanade feature tracker", Intel, 2000; ``cv2.calcOpticalFlowPyrLK``),
  starting from where the previous twist predicts them (the interaction matrix, eq. 13, applied
  to the last velocity), and kept only if tracking back lands within ``fb_px`` of where they
  started (the forward–backward check: Z. Kalal, K. Mikolajczyk & J. Matas, "Forward-backward
  error: automatic detection of tracking failures", ICPR 2010).
- Stereo: each left point is tracked by LK into the right image from the disparity it had in the
  previous frame (or, for a new point, from the disparity plane of the previous frame's points),
  and kept only if, in rectified coordinates, the counterpart lies on the same row (|Δy| <=
  ``epipolar_px``) at a disparity within the searched range: the rectified epipolar constraint of
  §2.3.3 used as a test instead of a search.
- Rectification (§2.3.1–2.3.2) is applied to the images reduced by 2 (``HalfRectifier``), a
  quarter of the pixels of the full remap. Tracking the raw images and rectifying only the point
  coordinates (``cv2.undistortPoints``) was tried and is cheaper still, but the two cameras'
  distortions differ across a patch, and LK's translation then comes out biased by ~0.01 px of
  disparity: +23 µm in distance at 0.45 m against ~0 on rectified images (survey flight).
- New points come from FAST corners (E. Rosten & T. Drummond, ECCV 2006), the strongest one per
  cell of a grid, in cells not already holding a tracked point, so they cover the image evenly.

All LK runs on these half-resolution images (2 x 2 block means, then remapped): underwater images
(the rendered ones too) are blurred by forward scatter, so little texture is lost, while building
LK's pyramids and its windows, the dominant costs (LK on 300 points took ~9 ms per call at full
resolution here), shrink fourfold. On the rendered survey flight the velocity errors fell 3-4x
against the paper's configuration and the distance errors stay at ~10 µm (the paper's ~7 µm:
fewer points, coarser pixels); ``benchmarks/pipeline.py`` measures both.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from rovlib.calibration.rectification import undistort_rectify_map
from rovlib.core.small_arrays import norm2

LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.01)
# LK's minimum-eigenvalue threshold (of the window's gradient matrix per pixel), stricter than
# cv2's default 1e-4: a nearly flat patch is moved by noise, not by the scene.
MIN_EIGEN = 1e-3
#: the least correlation coefficient of an LK match's patches (``patch_ncc``): the template
#: search's ccoeff limit (``rovlib.vision.stereo.MAX_COST``: cost 0.2), for LK's matches too
MIN_NCC = 0.8
MIN_PATCH_STD = 1.5  # DN, half-resolution patches (2 x 2 means halve the ~2 DN sensor noise)
FAST_THRESHOLD = 20  # DN, the first FAST threshold; then adapted within FAST_LIMITS
FAST_LIMITS = (5, 80)


def reduce(image: np.ndarray) -> np.ndarray:
    """The image at half resolution, each pixel the mean of a 2 x 2 block (``to_half``)."""
    height, width = image.shape[:2]
    return cv2.resize(image, (width // 2, height // 2), interpolation=cv2.INTER_AREA)


def to_half(points: np.ndarray) -> np.ndarray:
    """Full-resolution pixel coordinates -> those of ``reduce``'s image (pixel centres at
    integers: half-pixel i covers full pixels 2i and 2i + 1, centred at 2i + 0.5)."""
    return ((np.asarray(points, np.float32) - 0.5) * 0.5).astype(np.float32)


def to_full(points: np.ndarray) -> np.ndarray:
    """``reduce``'s pixel coordinates -> full-resolution ones (inverse of ``to_half``)."""
    return (np.asarray(points, np.float32) * 2.0 + 0.5).astype(np.float32)


def lk(first: np.ndarray, second: np.ndarray, points: np.ndarray, guess: np.ndarray | None,
       window: int, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """LK from ``first`` to ``second`` (N x 2 float32 -> N x 2, ok), from ``guess`` if given."""
    if len(points) == 0:
        return np.empty((0, 2), np.float32), np.zeros(0, bool)
    p0 = np.ascontiguousarray(points, np.float32).reshape(-1, 1, 2)
    flags = 0
    if guess is not None:
        p1 = np.ascontiguousarray(guess, np.float32).reshape(-1, 1, 2).copy()
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW
    else:
        p1 = None
    p1, status, _ = cv2.calcOpticalFlowPyrLK(first, second, p0, p1, winSize=(window, window),
                                             maxLevel=levels, criteria=LK_CRITERIA, flags=flags,
                                             minEigThreshold=MIN_EIGEN)
    p1 = p1.reshape(-1, 2)
    ok = status.ravel().astype(bool) & np.isfinite(p1).all(axis=1)
    height, width = second.shape[:2]
    margin = window / 2
    ok &= (p1[:, 0] >= margin) & (p1[:, 0] <= width - 1 - margin) & \
          (p1[:, 1] >= margin) & (p1[:, 1] <= height - 1 - margin)
    return p1, ok


def patch_ncc(first: np.ndarray, second: np.ndarray, a: np.ndarray, b: np.ndarray,
              window: int) -> np.ndarray:
    """Zero-mean normalised cross-correlation (the paper's correlation coefficient, §2.3.3,
    ``TM_CCOEFF_NORMED``) of the ``window`` x ``window`` patch of ``first`` around each point of
    ``a`` with that of ``second`` around the matching point of ``b`` (N x 2, sub-pixel: bilinear).
    LK reports where it converged, not how well the patches agree: on noise, blur or a blank
    image it converges somewhere all the same. A patch without contrast (std below
    ``MIN_PATCH_STD``) scores 0. Returns N scores in [-1, 1]."""
    n = len(a)
    if n == 0:
        return np.zeros(0)
    r = (window - 1) / 2.0
    offsets = np.arange(window, dtype=np.float32) - np.float32(r)
    ox, oy = np.meshgrid(offsets, offsets)
    patches = []
    for image, points in ((first, a), (second, b)):
        points = np.asarray(points, np.float32)
        map_x = (points[:, 0, None, None] + ox).reshape(n, -1)  # one row a point: row_search
        map_y = (points[:, 1, None, None] + oy).reshape(n, -1)
        patch = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        patch = patch.reshape(n, window * window).astype(np.float32)
        patches.append(patch - patch.mean(axis=1, keepdims=True))
    p, q = patches
    norm_p, norm_q = np.sqrt((p * p).sum(axis=1)), np.sqrt((q * q).sum(axis=1))
    flat = (norm_p < MIN_PATCH_STD * window) | (norm_q < MIN_PATCH_STD * window)
    score = (p * q).sum(axis=1) / np.maximum(norm_p * norm_q, 1e-6)
    return np.where(flat, 0.0, score)


def row_search(left: np.ndarray, right: np.ndarray, points: np.ndarray, guess: np.ndarray,
               row_offset: float, radius: int, window: int,
               maps=None, distinct: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(disparity, ok): each left point's disparity (N, px of these images) found along its row
    of ``right`` (moved by ``row_offset``) within ``radius`` px of ``guess`` by the correlation
    coefficient of ``window`` x ``window`` patches (§2.3.3's row template search, about a guess:
    ``radius`` = 3 is 7 positions), refined by a parabola through the best and its neighbours.
    Patches are sampled at the points' sub-pixel positions (bilinear), all at once. ``ok`` is
    False where the best score is below ``MIN_NCC``, at the ends of the range (the match may lie
    beyond it) or a patch has no contrast (``MIN_PATCH_STD``). With ``maps`` (each camera's
    float rectification maps, ``float_maps``) ``left`` and ``right`` are the raw images and only
    the patches are rectified: the points are in rectified coordinates all the same. With
    ``distinct`` > 0, ``ok`` is also False where another peak of the score, two or more shifts
    from the best, comes within ``distinct`` of it: over a repeating floor (a pool's grid) or along an edge the row has
    more than one match, and a wide search about a guess would take the wrong one."""
    n = len(points)
    if n == 0:
        return np.zeros(0), np.zeros(0, bool)
    points = np.asarray(points, np.float32)
    guess = np.asarray(guess, np.float32)
    ox, oy, sx, sy, shifts = _search_offsets(window, radius)
    # one row of coordinates per point: cv2.remap is ~25 % faster on wide rows than on
    # window-wide ones, and samples each position alike whatever the layout
    map_x = (points[:, 0, None, None] + ox).reshape(n, -1)
    map_y = (points[:, 1, None, None] + oy).reshape(n, -1)
    patch = _sample(left, map_x, map_y, None if maps is None else maps[0])
    patch = patch.reshape(n, window, window).astype(np.float32)
    # the right strip: the template's columns at every shift, on the offset row
    strip_x = (points[:, 0, None, None] - guess[:, None, None] + sx).reshape(n, -1)
    strip_y = (points[:, 1, None, None] + np.float32(row_offset) + sy).reshape(n, -1)
    strip = _sample(right, strip_x, strip_y, None if maps is None else maps[1])
    strip = strip.reshape(n, window, window + 2 * radius).astype(np.float32)
    # the correlation coefficient at every shift, from sliding sums: the right window starting
    # at strip column j has disparity guess + radius - j (a larger disparity lies further left)
    p = patch - patch.mean(axis=(1, 2), keepdims=True)
    norm_p = np.sqrt((p * p).sum(axis=(1, 2)))
    views = np.lib.stride_tricks.sliding_window_view(strip, window, axis=2)  # n, w, 2r+1, w
    cross = np.einsum("nrc,nrjc->nj", p, views)  # Σ p c: p has zero mean
    columns, squares = strip.sum(axis=1), (strip * strip).sum(axis=1)
    area = float(window * window)
    sums = np.lib.stride_tricks.sliding_window_view(columns, window, axis=1).sum(axis=2)
    sums2 = np.lib.stride_tricks.sliding_window_view(squares, window, axis=1).sum(axis=2)
    norm_q = np.sqrt(np.maximum(sums2 - sums * sums / area, 0.0))
    score = (cross / np.maximum(norm_p[:, None] * norm_q, 1e-6))[:, ::-1]  # ascending disparity
    norm_q = norm_q[:, ::-1]
    best = np.argmax(score, axis=1)
    rows = np.arange(n)
    inner = (best > 0) & (best < 2 * radius)
    c0 = score[rows, best]
    cm = score[rows, np.clip(best - 1, 0, 2 * radius)]
    cp = score[rows, np.clip(best + 1, 0, 2 * radius)]
    curvature = cm - 2 * c0 + cp
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(inner & (curvature < 0), 0.5 * (cm - cp) / curvature, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    disparity = guess + shifts[best] + delta
    flat = (norm_p < MIN_PATCH_STD * window) | (norm_q[rows, best] < MIN_PATCH_STD * window)
    ok = inner & (c0 >= MIN_NCC) & ~flat
    if distinct > 0:  # the best other peak (a local maximum), not the best one's own slope
        padded = np.pad(score, ((0, 0), (1, 1)), constant_values=-np.inf)
        peak = (score >= padded[:, :-2]) & (score >= padded[:, 2:])
        away = np.abs(np.arange(2 * radius + 1)[None, :] - best[:, None]) >= 2
        ok &= c0 - np.where(peak & away, score, -np.inf).max(axis=1) >= distinct
    return disparity.astype(np.float64), ok


@functools.lru_cache(maxsize=8)
def _search_offsets(window: int, radius: int):
    """``row_search``'s sample offsets about a point (px, float32), made once per size and
    read-only: the patch's (ox, oy), ``window`` x ``window``; the strip's (sx, sy), ``window`` x
    (``window`` + 2 ``radius``), the template's columns at every shift; and the shifts."""
    half = (window - 1) / 2.0
    offsets = np.arange(window, dtype=np.float32) - np.float32(half)
    wide = np.arange(-radius, window + radius, dtype=np.float32) - np.float32(half)
    grids = (*np.meshgrid(offsets, offsets), *np.meshgrid(wide, offsets),
             np.arange(-radius, radius + 1, dtype=np.float32))
    for grid in grids:
        grid.setflags(write=False)
    return grids


def float_maps(maps) -> tuple[np.ndarray, np.ndarray]:
    """A camera's rectification maps (as ``cv2.remap`` takes them) as two float32 arrays: the
    raw pixel (x, y) of every rectified pixel, to be interpolated at sub-pixel positions."""
    first, second = maps
    if first.dtype == np.float32 and first.ndim == 2:
        return first, second
    return cv2.convertMaps(first, second, cv2.CV_32FC1)


def _sample(image, x, y, maps):
    """``image`` at (x, y) (bilinear); with ``maps``, (x, y) are rectified and ``image`` raw."""
    if maps is not None:
        x, y = (cv2.remap(m, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                for m in maps)
    return cv2.remap(image, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def track_fb(first, second, points, guess, window, levels, fb_px):
    """LK forward, then back; a point is kept if it returns within ``fb_px`` of its start."""
    forward, ok = lk(first, second, points, guess, window, levels)
    if not ok.any() or fb_px <= 0:  # fb_px <= 0: no backward check
        return forward, ok
    # Back from where it landed, starting at where it began: a correct track needs no search
    # on the way back, only refinement, so one pyramid level above the image is enough.
    back, ok_back = lk(second, first, forward[ok], points[ok], window, 1)
    good = ok_back & (norm2(back - points[ok]) <= fb_px)
    ok[np.flatnonzero(ok)[~good]] = False
    return forward, ok


def detect(image: np.ndarray, occupied: np.ndarray, cell: float, wanted: int,
           threshold: int = 20, border: int = 8, where=None) -> tuple[np.ndarray, int]:
    """Up to ``wanted`` FAST corners (M x 2 float32), the strongest per empty ``cell`` x ``cell``
    square; ``occupied`` (K x 2) are points already held, whose cells are skipped; ``where``, if
    given, maps the corners (M x 2) to a mask of those worth keeping. Also returns
    the threshold for the next call: FAST's cost and count grow as its threshold falls, and the
    contrast that gives enough corners differs from scene to scene, so it follows the count
    (between ``FAST_LIMITS``)."""
    if wanted <= 0:
        return np.empty((0, 2), np.float32), threshold
    keypoints = cv2.FastFeatureDetector_create(int(threshold), True).detect(image)
    points = np.asarray(cv2.KeyPoint_convert(keypoints), np.float32).reshape(-1, 2)
    response = np.array([k.response for k in keypoints], np.float32)
    height, width = image.shape[:2]
    inside = (points[:, 0] >= border) & (points[:, 0] < width - border) & \
             (points[:, 1] >= border) & (points[:, 1] < height - border)
    found = len(points)
    if where is not None and len(points):
        inside &= where(points)
        found = int(inside.sum())  # where they are wanted: a corner elsewhere does not count
    points, response = points[inside], response[inside]
    if found < 4 * wanted:
        threshold = max(FAST_LIMITS[0], int(threshold * 0.7))
    elif found > 20 * wanted:
        threshold = min(FAST_LIMITS[1], int(threshold * 1.3) + 1)
    if not found:
        return np.empty((0, 2), np.float32), threshold
    columns = int(np.ceil(width / cell))
    cells = (points[:, 1] // cell).astype(np.int64) * columns + (points[:, 0] // cell).astype(
        np.int64)
    if len(occupied):
        held = np.floor(np.asarray(occupied, float) / cell).astype(np.int64)
        held = held[:, 1] * columns + held[:, 0]
        # the held cells as a lookup table over the corners' cell ids (np.isin sorts both lists,
        # 16x the instructions); a held id beyond those ids matches none of them
        size = int(cells.max()) + 1 if len(cells) else 0
        taken = np.zeros(size, bool)
        taken[held[(held >= 0) & (held < size)]] = True
        free = ~taken[cells]
        points, response, cells = points[free], response[free], cells[free]
    order = np.argsort(-response, kind="stable")
    _, first = np.unique(cells[order], return_index=True)
    best = order[first]
    best = best[np.argsort(-response[best], kind="stable")][:wanted]
    return points[best].astype(np.float32), threshold


def similarity_guess(first, second, points, orb, minimum: int = 15):
    """Where ``points`` of ``first`` should be in ``second`` by a similarity transform fitted
    (RANSAC) to ORB matches between the two images, or None: the fallback when LK loses them."""
    k1, d1 = orb.detectAndCompute(first, None)
    k2, d2 = orb.detectAndCompute(second, None)
    if d1 is None or d2 is None or len(k1) < minimum or len(k2) < minimum:
        return None
    matches = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(d1, d2, k=2)
    pairs = [(m.queryIdx, m.trainIdx) for m, *rest in matches
             if rest and m.distance < 0.8 * rest[0].distance]
    if len(pairs) < minimum:
        return None
    pairs = np.array(pairs)
    a = cv2.KeyPoint_convert(k1)[pairs[:, 0]]
    b = cv2.KeyPoint_convert(k2)[pairs[:, 1]]
    transform, inliers = cv2.estimateAffinePartial2D(a, b, method=cv2.RANSAC,
                                                     ransacReprojThreshold=2.0)
    if transform is None or inliers is None or int(inliers.sum()) < minimum:
        return None
    return (points @ transform[:, :2].T + transform[:, 2]).astype(np.float32)


class HalfRectifier:
    """Undistort-and-rectify maps from a raw image reduced by 2 (``reduce``) to the rectified
    image at half resolution: rectified half pixel (u, v) is full rectified pixel (2u + 0.5,
    2v + 0.5) (``to_full``), so points tracked in it are in rectified coordinates already. The
    maps follow the rig's lens model (``rovlib.calibration.rectification.undistort_rectify_map``),
    as float pairs (CV_32FC1)."""

    def __init__(self, calibration):
        c = calibration
        width, height = c.image_size
        self.size = (width // 2, height // 2)
        half = np.diag([0.5, 0.5, 1.0])
        shift = np.array([[1.0, 0.0, -0.25], [0.0, 1.0, -0.25], [0.0, 0.0, 1.0]])
        self._maps = []
        for K, D, R, P in ((c.K1, c.D1, c.R1, c.P1), (c.K2, c.D2, c.R2, c.P2)):
            K_half = shift @ half @ np.asarray(K, float)  # x_half = (x - 0.5) / 2
            P_half = shift @ half @ np.asarray(P, float)[:, :3]
            # float maps: remap interpolates at the exact raw position (CV_16SC2 rounds it to
            # 1/32 px) and, on this OpenCV, in 0.25 ms a 384 x 288 image, not 0.40 ms (the
            # bench's fast loop: 8 % faster; docs/design.md § Methods)
            self._maps.append(undistort_rectify_map(c.model, K_half, D, R, P_half, self.size,
                                                    cv2.CV_32FC1))

    def rectify(self, image: np.ndarray, side: int) -> np.ndarray:
        """The half-resolution rectified image of camera ``side`` (0 left, 1 right)."""
        return self.remap(reduce(image), side)

    def remap(self, half: np.ndarray, side: int) -> np.ndarray:
        """``rectify`` of an image already reduced (``reduce``): enhanced at half resolution, at
        a quarter of the cost."""
        return cv2.remap(half, *self._maps[side], cv2.INTER_LINEAR)
