"""Pixel rays through a distorted lens, and where they meet the seabed.

The geometry of rendering of ``rovlib.sim.camera``'s docstring: each pixel's ray (``_Lens``, cached
per camera), its hit on a flat bottom (``_plane``), on relief and obstacles on a coarse grid
(``_intersect_coarse``: fixed-point steps where they contract, else a linear march and regula falsi,
``_march``), exactly where needed (``_intersect_exact``, ``_refine_crops``), and the bottom's normal.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from rovlib.sim.chessboard import cached_pixel_rays
from rovlib.sim.scene import Seabed

BLOCK = 8              # pixels per side of the coarse grid (radiometry, first ray-bottom hits)
MAX_RANGE_M = 50.0     # rays meeting the bottom farther than this see open water
MARCH_STEPS = 16       # linear-search steps through the bottom's slab (relief, obstacles), at most
MARCH_STEP_M = 0.012   # ... each about this deep (at least 6 steps)
BISECT_STEPS = 8       # regula-falsi steps after the linear search, at most
CONVERGED_M = 1e-7     # ... a ray stops once its estimate moves less than this
REFINE_STEPS = 2       # full-resolution fixed-point steps


_MIN_DZ = 1e-6


class _Lens:
    """One camera's cached rays: normalised (x, y) at every pixel centre and on the coarse grid."""

    def __init__(self, K: np.ndarray, D: np.ndarray, size: tuple[int, int]):
        width, height = size
        rays = cached_pixel_rays(K, D, size, supersample=1)  # shared with chessboard renders
        self.size = size
        self.K, self.D = K, D
        self._grid = None
        self.x = np.ascontiguousarray(rays[:, 0].reshape(height, width), np.float32)
        self.y = np.ascontiguousarray(rays[:, 1].reshape(height, width), np.float32)
        self.xy = np.ascontiguousarray(np.dstack([self.x, self.y]))
        coarse = (max(1, round(width / BLOCK)), max(1, round(height / BLOCK)))
        # Block means of the rays are the rays through block centres to O(distortion curvature).
        self.coarse_xy = np.stack([cv2.resize(self.x, coarse, interpolation=cv2.INTER_AREA),
                                   cv2.resize(self.y, coarse, interpolation=cv2.INTER_AREA)],
                                  axis=0).astype(np.float64)
        self.coarse_norm = np.sqrt(self.coarse_xy[0] ** 2 + self.coarse_xy[1] ** 2 + 1)
        border = np.zeros((height, width), bool)
        border[[0, -1], :] = True
        border[:, [0, -1]] = True
        self.border = np.stack([self.x[border], self.y[border]], axis=1).astype(np.float64)

    @property
    def grid(self) -> np.ndarray:
        """Pixel coordinates (u, v) of every pixel centre, H x W x 2 float32 (motion blur)."""
        if self._grid is None:
            width, height = self.size
            u, v = np.meshgrid(np.arange(width, dtype=np.float32),
                               np.arange(height, dtype=np.float32))
            self._grid = np.ascontiguousarray(np.dstack([u, v]))
        return self._grid


def _plane(lens: _Lens, row: np.ndarray) -> np.ndarray:
    """row . (x, y, 1) at every pixel, float32, in one pass."""
    return cv2.addWeighted(lens.x, float(row[0]), lens.y, float(row[1]), float(row[2]))


def _intersect_coarse(seabed: Seabed, origin: np.ndarray, direction: np.ndarray,
                      fast: bool = True) -> np.ndarray:
    """t of the first hit of rays origin + t direction (3 x ...) with the bottom; inf for none.

    Linear search through the slab [shallowest, deepest], then regula falsi (Illinois rule).
    ``fast`` looks the relief up with cv2.remap in float32 (the renderer's grid), else float64;
    it also sends the rays that can meet no obstacle over a relief gentle enough
    (``_smooth_hits``) to fixed-point steps instead: along such a ray the bottom is met once.
    """
    shape = direction.shape[1:]
    direction = direction.reshape(3, -1)
    dz = direction[2]
    ok = dz > _MIN_DZ
    safe_dz = np.where(ok, dz, 1.0)
    top = np.maximum((seabed.shallowest - origin[2]) / safe_dz, 0.0)
    bottom = (seabed.deepest - origin[2]) / safe_dz
    result = np.full(dz.shape, np.inf)
    rays = np.arange(dz.size)  # the rays still to intersect
    if fast:
        # Which rays can meet which obstacle within the slab, found once: a ray's segment from
        # `top` to `bottom` lies in the box its end points span, and an obstacle is 0 outside its
        # bounds, so the max over the obstacles a ray's box overlaps is ``raised``'s.
        reach = []
        any_reach = np.zeros(dz.shape, bool)
        if seabed.obstacles and dz.size:
            ends = [origin[i] + direction[i] * t for i in (0, 1) for t in (top, bottom)]
            x_lo, x_hi = np.minimum(ends[0], ends[1]), np.maximum(ends[0], ends[1])
            y_lo, y_hi = np.minimum(ends[2], ends[3]), np.maximum(ends[2], ends[3])
            for obstacle in seabed.obstacles_near(x_lo.min(), x_hi.max(), y_lo.min(),
                                                  y_hi.max()):
                x0, x1, y0, y1 = obstacle.bounds()
                meets = (x_lo <= x1) & (x_hi >= x0) & (y_lo <= y1) & (y_hi >= y0)
                if meets.any():
                    reach.append((obstacle, meets))
                    any_reach |= meets

        def depth(north, east, index):
            relief = _relief_flat(seabed, north, east, origin)
            result = seabed.depth + relief
            if reach:
                x, y = origin[0] + north, origin[1] + east
                raised = np.zeros(x.shape, np.result_type(x, np.float32))
                for obstacle, meets in reach:
                    sel = np.flatnonzero(meets[index])
                    if sel.size:
                        raised[sel] = np.maximum(raised[sel],
                                                 obstacle.height_at(x[sel], y[sel]))
                result = result - raised
            return result

        smooth = ok & ~any_reach
        if smooth.any():
            hits = _smooth_hits(seabed, origin, direction[:, smooth])
            if hits is not None:
                result[smooth] = hits
                rays = np.flatnonzero(~smooth)
    else:
        def depth(north, east, index):
            return seabed.depth_at(origin[0] + north, origin[1] + east)
    if rays.size:
        result[rays] = _march(origin, direction[:, rays], ok[rays], top[rays], bottom[rays],
                              seabed, lambda n, e, i: depth(n, e, rays[i]))
    return result.reshape(shape)


def _relief_flat(seabed: Seabed, north: np.ndarray, east: np.ndarray, origin) -> np.ndarray:
    """``seabed.relief_fast`` at 1-D float64 offsets (remap wants 2-D maps under 32767 a side)."""
    n = north.size
    width = max(1, min(n, 16384))
    rows = -(-n // width)
    north32 = np.zeros(rows * width, np.float32)
    east32 = np.zeros(rows * width, np.float32)
    north32[:n], east32[:n] = north, east
    return seabed.relief_fast(north32.reshape(rows, width), east32.reshape(rows, width),
                              origin[:2]).ravel()[:n]


def _smooth_hits(seabed: Seabed, origin, direction) -> np.ndarray | None:
    """Hits of rays that meet no obstacle, by fixed-point steps t <- (D(p + t d) - p_z) / d_z
    from the base plane; None if the relief is too steep for them to contract fast.

    Along a ray z(t) - D(t) grows at a rate of at least d_z - s |d_xy| (s the relief's largest
    slope), so with s |d_xy| / d_z = k < 1 the bottom is met exactly once and the steps contract
    by k; k <= 0.5 and enough steps for the relief's amplitude to shrink below 1e-7 m.
    """
    dz = direction[2]
    k = seabed.relief_slope * float(np.max(np.hypot(direction[0], direction[1]) / dz))
    if k > 0.5:
        return None
    t = (seabed.depth - origin[2]) / dz
    if seabed._relief is None:
        return t
    steps = int(min(30, max(2, math.ceil(math.log(1e-7 / max(seabed.relief_amplitude, 1e-12))
                                         / math.log(max(k, 1e-3))))))
    for _ in range(steps):
        relief = _relief_flat(seabed, t * direction[0], t * direction[1], origin)
        t = (seabed.depth + relief - origin[2]) / dz
    return t


def _march(origin, direction, ok, top, bottom, seabed: Seabed, depth) -> np.ndarray:
    """``_intersect_coarse``'s robust search for 3 x N rays: linear search, then Illinois."""
    dz = direction[2]

    def below(t, index):  # z(t) - D(x(t), y(t)): positive once the ray is under the bottom
        return origin[2] + t * dz[index] - depth(t * direction[0, index],
                                                  t * direction[1, index], index)

    # The linear search, every step at once: the first step at or below the bottom brackets the
    # hit with the step before it (step 0 already below: the hit is at `top`).
    steps = int(min(MARCH_STEPS, max(6, math.ceil((seabed.deepest - seabed.shallowest)
                                                   / MARCH_STEP_M))))
    k = np.arange(steps + 1).reshape(-1, 1)
    t_k = top + (bottom - top) * k / steps
    all_rays = np.tile(np.arange(dz.size), steps + 1)
    g_k = below(t_k.ravel(), all_rays).reshape(t_k.shape)
    under = g_k >= 0
    found = under.any(axis=0)
    first = np.argmax(under, axis=0)[None]
    before = np.maximum(first - 1, 0)
    lo = np.where(found, np.take_along_axis(t_k, before, 0)[0], np.nan)
    hi = np.where(found, np.take_along_axis(t_k, first, 0)[0], np.nan)
    g_lo = np.where(found, np.take_along_axis(g_k, before, 0)[0], 0.0)
    g_hi = np.where(found, np.take_along_axis(g_k, first, 0)[0], 0.0)
    result = np.full(dz.shape, np.inf)
    bracket = found & ok & (hi > lo)
    result[found & ok & ~(hi > lo)] = lo[found & ok & ~(hi > lo)]
    if bracket.any():
        index = np.flatnonzero(bracket)
        a, b = lo[index], hi[index]
        ga, gb = g_lo[index], g_hi[index]
        side = np.zeros(a.shape)
        estimate = _secant(a, b, ga, gb)
        result[index] = estimate
        # The Illinois rule converges superlinearly, so a step that moves the estimate less than
        # CONVERGED_M leaves it that close to the root: such rays stop (most do after 3 or 4
        # steps, walls take up to BISECT_STEPS), and the loop ends once none is left.
        for _ in range(BISECT_STEPS):
            m = np.clip(estimate, a, b)
            gm = below(m, index)
            left = gm < 0  # still above: the hit is in [m, b]
            # Illinois: halve the weight of an end point that stays twice in a row.
            ga = np.where(left, gm, np.where(side < 0, ga * 0.5, ga))
            a = np.where(left, m, a)
            gb = np.where(~left, gm, np.where(side > 0, gb * 0.5, gb))
            b = np.where(~left, m, b)
            side = np.where(left, 1.0, -1.0)
            moved = estimate
            estimate = _secant(a, b, ga, gb)
            result[index] = estimate
            going = np.abs(estimate - moved) > CONVERGED_M
            if not going.any():
                break
            if not going.all():
                index, a, b, ga, gb, side, estimate = (
                    v[going] for v in (index, a, b, ga, gb, side, estimate))
    return result


def _secant(a, b, ga, gb):
    """Where the chord through (a, ga) and (b, gb) crosses zero (b where it is flat)."""
    return b - gb * (b - a) / np.where(gb - ga != 0, gb - ga, 1.0)


def _intersect_exact(seabed: Seabed, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Like ``_intersect_coarse`` (3 x N directions), polished by fixed-point steps; inf if none."""
    origin = np.asarray(origin, float)
    dz = direction[2]
    if seabed.is_flat:
        with np.errstate(divide="ignore"):
            t = np.where(dz > _MIN_DZ, (seabed.depth - origin[2]) / np.where(dz > _MIN_DZ, dz, 1),
                         np.inf)
    else:
        t = _intersect_coarse(seabed, origin, direction, fast=False)
        good = np.isfinite(t)
        for _ in range(5):
            p = origin.reshape(3, 1) + direction * np.where(good, t, 0.0)
            refined = (seabed.depth_at(p[0], p[1]) - origin[2]) / np.where(good, dz, 1.0)
            t = np.where(good, refined, t)
    t = np.where(t > MAX_RANGE_M, np.inf, t)
    return t


def _coarse_points(origin, direction, t):
    hit = np.isfinite(t)
    return (origin[0] + direction[0] * t)[hit], (origin[1] + direction[1] * t)[hit], hit


def _obstacle_crops(seabed: Seabed, hits, shape):
    """Per obstacle in view: the full-resolution pixel rectangle where it can be seen: around
    the coarse hits on its support (height > 0, a disc or a rectangle at any yaw; within its
    axis-aligned bounds, up to four times tighter), one block of margin around them."""
    x, y, hit = hits
    rows_idx, cols_idx = np.nonzero(hit)
    height, width = shape
    crops = []
    if not x.size:
        return crops
    for obstacle in seabed.obstacles_near(x.min(), x.max(), y.min(), y.max()):
        x0, x1, y0, y1 = obstacle.bounds()
        inside = np.flatnonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
        inside = inside[obstacle.height_at(x[inside], y[inside]) > 0]
        if not inside.size:
            continue
        r, c = rows_idx[inside], cols_idx[inside]
        # One coarse block of margin on each side, scaled to full resolution.
        scale_r, scale_c = height / hit.shape[0], width / hit.shape[1]
        top = max(0, int((r.min() - 1) * scale_r))
        bottom = min(height, int(math.ceil((r.max() + 2) * scale_r)))
        left = max(0, int((c.min() - 1) * scale_c))
        right = min(width, int(math.ceil((c.max() + 2) * scale_c)))
        crops.append((obstacle, slice(top, bottom), slice(left, right)))
    return crops


def _border_strips(shape, coarse_shape) -> list:
    """(None, rows, cols) of the image's border strips outside the outermost coarse samples."""
    height, width = shape
    margin_r = int(math.ceil(height / coarse_shape[0] / 2))
    margin_c = int(math.ceil(width / coarse_shape[1] / 2))
    return [(None, slice(0, margin_r), slice(0, width)),
            (None, slice(height - margin_r, height), slice(0, width)),
            (None, slice(margin_r, height - margin_r), slice(0, margin_c)),
            (None, slice(margin_r, height - margin_r), slice(width - margin_c, width))]


def _refine_crops(seabed: Seabed, origin, t, lens: _Lens, R_wc, crops) -> list:
    """``REFINE_STEPS`` fixed-point steps t <- (D(p + t d) - p_z) / d_z of the full-resolution t
    (in place) inside each obstacle's crop, with every obstacle whose crop overlaps it, d the
    pixels' rays R_wc (x, y, 1). Returns (rows, cols, d_x, d_y) of each crop."""
    # The base plane's height below the centre, in float64 before the float32 arithmetic.
    below = np.float32(seabed.depth - origin[2])
    x0, y0 = np.float32(origin[0]), np.float32(origin[1])
    done = []
    for _, rows, cols in crops:
        near = [o for o, r, c in crops if o is not None and r.start < rows.stop
                and rows.start < r.stop and c.start < cols.stop and cols.start < c.stop]
        x, y = lens.x[rows, cols], lens.y[rows, cols]
        dxc, dyc, dzc = (cv2.addWeighted(x, float(R_wc[i, 0]), y, float(R_wc[i, 1]),
                                         float(R_wc[i, 2])) for i in range(3))
        tc = t[rows, cols]
        for _ in range(REFINE_STEPS):
            # In place where the arrays are ours: crops reach 10^5 pixels.
            north, east = tc * dxc, tc * dyc
            bottom = seabed.relief_fast(north, east, origin[:2])  # relief - raised + below
            if near:
                north += x0
                east += y0
                raised = near[0].height_at(north, east)
                for obstacle in near[1:]:
                    np.maximum(raised, obstacle.height_at(north, east), out=raised)
                bottom -= raised
            bottom += below
            tc = np.divide(bottom, dzc, out=bottom)
        t[rows, cols] = tc
        done.append((rows, cols, dxc, dyc))
    return done


def _up_normal(seabed: Seabed, points: np.ndarray) -> np.ndarray:
    """Unit normals of the bottom pointing up (towards -z), at 3 x ... points."""
    if seabed.is_flat:
        normal = np.zeros_like(points)
        normal[2] = -1.0
        return normal
    step = 2e-3
    x, y = points[0], points[1]
    gx = (seabed.depth_at(x + step, y) - seabed.depth_at(x - step, y)) / (2 * step)
    gy = (seabed.depth_at(x, y + step) - seabed.depth_at(x, y - step)) / (2 * step)
    norm = np.sqrt(gx**2 + gy**2 + 1)
    return np.stack([gx / norm, gy / norm, -1 / norm])


def _up_normal_fast(seabed: Seabed, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``_up_normal`` at 3 x H x W points with the renderer's float32 relief look-up (relative
    to ``origin``) and only the obstacles near them: the radiometry's coarse grid."""
    if seabed.is_flat:
        return _up_normal(seabed, points)
    step = 2e-3
    x, y = points[0], points[1]
    north, east = x - origin[0], y - origin[1]
    near = []  # each obstacle with the points within a step of its bounds: it is 0 elsewhere
    for obstacle in seabed.obstacles_near(x.min() - step, x.max() + step, y.min() - step,
                                          y.max() + step):
        x0, x1, y0, y1 = obstacle.bounds()
        inside = np.nonzero((x >= x0 - step) & (x <= x1 + step)
                            & (y >= y0 - step) & (y <= y1 + step))
        if inside[0].size:
            near.append((obstacle, inside, x[inside], y[inside]))

    def depth(dn: float, de: float) -> np.ndarray:
        relief = seabed.relief_fast((north + dn).astype(np.float32),
                                    (east + de).astype(np.float32), origin[:2])
        result = relief.astype(np.float64)
        for obstacle, inside, xs, ys in near:
            result[inside] = np.minimum(result[inside],
                                        relief[inside] - obstacle.height_at(xs + dn, ys + de))
        return result

    gx = (depth(step, 0.0) - depth(-step, 0.0)) / (2 * step)
    gy = (depth(0.0, step) - depth(0.0, -step)) / (2 * step)
    norm = np.sqrt(gx**2 + gy**2 + 1)
    return np.stack([gx / norm, gy / norm, -1 / norm])


def _fill_nan(values: np.ndarray) -> np.ndarray:
    """Replace NaNs (rays that miss) by the largest finite t, so interpolation stays finite."""
    out = values.copy()
    mask = ~np.isfinite(out)
    if not mask.any():
        return out
    out[mask] = np.nanmax(out)  # far: those pixels are masked as open water later anyway
    return out
