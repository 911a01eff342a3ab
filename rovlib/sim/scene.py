"""The seabed the simulated ROV flies over: a textured height field in the NED world frame.

World frame NED: x north, y east, z down, metres. The bottom is the surface z = D(x, y), the depth of
the bottom below the surface, with

    D(x, y) = depth + relief(x, y) - max_i h_i(x, y)

``depth`` a flat base (a swimming-pool floor, the paper's §3 trials), ``relief`` an optional smooth
undulation (a periodic random sum of plane waves, sampled once on a fine periodic grid and
interpolated bilinearly, so rendering can look it up with ``cv2.remap``), and h_i >= 0 the heights of
raised obstacles: ``Rock`` (a smooth cap h (1 - r^2/R^2)^2) and ``Box`` (a flat top whose sides rise
over ``edge`` metres as a smoothstep, so the height field stays continuous and ray intersection by
fixed-point iteration converges away from the walls).

Texture. The bottom's albedo (reflectance, 0..1, grey) is painted from above, as a function of
(x, y) only: texel (row, col) = (x / texel_m, y / texel_m), texel centres at whole numbers, repeating
with the texture's period in both directions. ``euvp_texture`` builds it from the 12 real underwater
photographs of ``data/underwater_euvp/raw`` (EUVP, Islam et al. 2020, MIT): each placement is a random
240-texel crop of a random photo, randomly rotated by a multiple of 90 degrees and mirrored, high-pass
filtered and normalised by its local contrast (the photos' open-water haze would otherwise leave
featureless patches), with a random contrast gain. Placements sit on a jittered grid (pitch 176
texels, +-16) on a torus and are blended with raised-cosine weights w_i as sum w_i p_i / sqrt(sum
w_i^2), which keeps the contrast of uncorrelated photos constant across the seams; the mosaic tiles
seamlessly. With the defaults (0.5 mm texels, 18 x 18 placements: 3168 texels) the period is
1.584 m, so a view from 0.6 m (about 0.53 x 0.40 m of bottom) never shows a repeat; one photo covers
12 cm of bottom.

References: Islam, Xia & Sattar, "Fast Underwater Image Enhancement for Improved Visual Perception",
IEEE RA-L 5(2), 2020 (the EUVP photographs); Policarpo, Oliveira & Comba, "Real-time relief mapping
on arbitrary polygonal surfaces", I3D 2005 (linear search then refinement for height-field rays, used
by ``rovlib.sim.camera``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from rovlib.calibration.rectification import read_gray
from rovlib.core.data import data_path
from rovlib.core.errors import RovlibError, as_finite, require_non_negative, require_positive

TEXEL_M = 0.5e-3       # metres of bottom per texel of the default texture
TILE_SIZE = 240        # texels of photo per placement of the EUVP mosaic (a crop of 256)
TILE_PITCH = 176       # texels between placements on the (jittered) grid
TILE_JITTER = 16       # each placement moves up to this many texels off the grid
TILE_RAMP = 40         # texels over which a placement's weight rises from 0 to 1
TEXTURE_MARGIN = 1536  # texels of wrapped padding the renderer adds (0.77 m: views up to ~0.6 m)
RELIEF_SAMPLES = 64    # relief grid samples per relief wavelength (bilinear error ~1e-3 of amplitude)


@dataclass(frozen=True, eq=False)
class SeabedTexture:
    """Albedo of the bottom (float32, 0..1, rows = north, columns = east), repeating with its size."""

    albedo: np.ndarray
    texel_m: float = TEXEL_M

    def __post_init__(self) -> None:
        require_positive("texture texel_m (metres per texel)", self.texel_m)
        albedo = np.asarray(self.albedo)
        if albedo.ndim != 2 or min(albedo.shape) < 2:
            raise RovlibError(f"texture albedo must be a 2-D grey image, got shape {albedo.shape}")
        albedo = np.ascontiguousarray(albedo, dtype=np.float32)
        if not np.all(np.isfinite(albedo)) or albedo.min() < 0 or albedo.max() > 1:
            raise RovlibError("texture albedo must be finite and within [0, 1]")
        albedo.setflags(write=False)
        object.__setattr__(self, "albedo", albedo)
        object.__setattr__(self, "texel_m", float(self.texel_m))

    @property
    def period_m(self) -> tuple[float, float]:
        """(north, east) extent after which the texture repeats, metres."""
        rows, cols = self.albedo.shape
        return rows * self.texel_m, cols * self.texel_m

    def padded_u16(self, level: int = 0, margin: int = TEXTURE_MARGIN) -> tuple[np.ndarray, float]:
        """Level ``level`` of the texture pyramid as uint16 (x 65535), extended by ``margin``
        wrapped texels right and down, and its texel size (texel_m x 2^level).

        For the renderer: a view that straddles the period's seam still samples inside the array,
        on ``cv2.remap``'s fast path; coarser levels (``cv2.pyrDown``, wrapping) keep far views
        from aliasing. Texel i of level L is centred at i 2^L texels of level 0. Built once per
        texture and level (44 MB for level 0 with the defaults).
        """
        cache = self.__dict__.setdefault("_pyramid", {})
        if (level, margin) not in cache:
            albedo = self.pyramid_level(level)
            rows, cols = albedo.shape
            index_r = np.arange(rows + margin) % rows
            index_c = np.arange(cols + margin) % cols
            padded = np.round(albedo * 65535).astype(np.uint16)[np.ix_(index_r, index_c)]
            padded.setflags(write=False)
            cache[(level, margin)] = (padded, self.texel_m * 2**level)
        return cache[(level, margin)]

    @property
    def levels(self) -> int:
        """How many pyramid levels exist (a level needs even sides of at least 64 texels)."""
        rows, cols = self.albedo.shape
        count = 1
        while rows % 2 == 0 and cols % 2 == 0 and min(rows, cols) >= 128:
            rows, cols, count = rows // 2, cols // 2, count + 1
        return count

    def pyramid_level(self, level: int) -> np.ndarray:
        """The albedo low-passed and halved ``level`` times with periodic borders (float32)."""
        if not 0 <= level < self.levels:
            raise RovlibError(f"texture level must be within 0..{self.levels - 1}, got {level!r}")
        albedo = self.albedo
        pad = 8
        for _ in range(level):
            wrapped = cv2.copyMakeBorder(albedo, pad, pad, pad, pad, cv2.BORDER_WRAP)
            albedo = cv2.pyrDown(wrapped)[pad // 2:-pad // 2, pad // 2:-pad // 2]
        return np.ascontiguousarray(albedo)

    def albedo_at(self, x, y) -> np.ndarray:
        """Bilinearly interpolated albedo at world points (x north, y east), float64."""
        return _bilinear_periodic(self.albedo, np.asarray(x, float) / self.texel_m,
                                  np.asarray(y, float) / self.texel_m)

    def with_markers(self, markers) -> SeabedTexture:
        """A copy with bright (or dark) discs painted at ``Marker`` positions, anti-aliased."""
        albedo = np.array(self.albedo, dtype=np.float32)
        rows, cols = albedo.shape
        for marker in markers:
            if not isinstance(marker, Marker):
                raise RovlibError(f"markers must be Marker objects, got {marker!r}")
            r_tex = marker.radius / self.texel_m
            if 2 * r_tex + 4 > min(rows, cols):
                raise RovlibError(f"marker radius {marker.radius} m does not fit the texture")
            centre_row, centre_col = marker.x / self.texel_m, marker.y / self.texel_m
            span = int(math.ceil(r_tex)) + 2
            row0, col0 = int(math.floor(centre_row)) - span, int(math.floor(centre_col)) - span
            rr, cc = np.mgrid[row0:row0 + 2 * span + 2, col0:col0 + 2 * span + 2]
            # Coverage of each texel by the disc, linear over one texel across the rim.
            coverage = np.clip(r_tex + 0.5 - np.hypot(rr - centre_row, cc - centre_col), 0, 1)
            index = (rr % rows, cc % cols)
            albedo[index] = (1 - coverage) * albedo[index] + coverage * marker.albedo
        return SeabedTexture(albedo, self.texel_m)


@dataclass(frozen=True)
class Marker:
    """A disc of uniform albedo painted on the texture, centred at world (x, y), radius metres."""

    x: float
    y: float
    radius: float = 0.005
    albedo: float = 1.0

    def __post_init__(self) -> None:
        as_finite("marker x", self.x)
        as_finite("marker y", self.y)
        require_positive("marker radius", self.radius)
        if not 0 <= as_finite("marker albedo", self.albedo) <= 1:
            raise RovlibError(f"marker albedo must be within [0, 1], got {self.albedo!r}")


def _scalar_safe(height_at):
    """Let a ``height_at`` that works in place on its temporaries take scalars and 0-d arrays
    (numpy returns scalars for those, which have no place to write to): x and y as arrays of
    x's dtype (at least float32), broadcast."""
    @functools.wraps(height_at)
    def wrapper(self, x, y):
        dtype = np.result_type(x, np.float32)
        x, y = np.broadcast_arrays(np.asarray(x, dtype), np.asarray(y, dtype))
        if x.ndim == 0:
            return height_at(self, x.reshape(1), y.reshape(1))[0]
        return height_at(self, x, y)
    return wrapper


@dataclass(frozen=True)
class Rock:
    """A smooth mound: height h (1 - r^2/R^2)^2 within radius R of (x, y); slope <= 1.54 h / R."""

    x: float
    y: float
    radius: float
    height: float

    def __post_init__(self) -> None:
        as_finite("rock x", self.x)
        as_finite("rock y", self.y)
        require_positive("rock radius", self.radius)
        require_positive("rock height", self.height)

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) outside which the rock has no height."""
        return (self.x - self.radius, self.x + self.radius,
                self.y - self.radius, self.y + self.radius)

    @property
    def max_slope(self) -> float:
        return 8 * self.height / (3 * math.sqrt(3) * self.radius)

    @_scalar_safe
    def height_at(self, x, y):
        """Height above the local bottom; keeps the dtype of x (float32 in the renderer)."""
        dtype = np.result_type(x, np.float32)
        # In place on the temporaries (the renderer calls this on crops of 10^5 pixels, where
        # allocating a new array per operation costs as much as the arithmetic).
        q = np.square(x - dtype.type(self.x))
        q += np.square(y - dtype.type(self.y))
        q *= dtype.type(1 / self.radius**2)
        np.minimum(q, dtype.type(1), out=q)
        np.subtract(dtype.type(1), q, out=q)
        np.square(q, out=q)
        return np.multiply(dtype.type(self.height), q, out=q)


@dataclass(frozen=True)
class Box:
    """A flat-topped block (a crate, a pipe support): length along ``yaw`` (rad from north), width,
    height; its sides rise over ``edge`` metres centred on the nominal outline."""

    x: float
    y: float
    length: float
    width: float
    height: float
    yaw: float = 0.0
    edge: float = 0.02

    def __post_init__(self) -> None:
        as_finite("box x", self.x)
        as_finite("box y", self.y)
        require_positive("box length", self.length)
        require_positive("box width", self.width)
        require_positive("box height", self.height)
        as_finite("box yaw", self.yaw)
        require_positive("box edge", self.edge)
        if self.edge > min(self.length, self.width):
            raise RovlibError(f"box edge {self.edge} m must not exceed its length or width")

    def bounds(self) -> tuple[float, float, float, float]:
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        half_l, half_w = self.length / 2 + self.edge / 2, self.width / 2 + self.edge / 2
        dx, dy = half_l * c + half_w * s, half_l * s + half_w * c
        return self.x - dx, self.x + dx, self.y - dy, self.y + dy

    @property
    def max_slope(self) -> float:
        return 1.5 * self.height / self.edge

    @_scalar_safe
    def height_at(self, x, y):
        dtype = np.result_type(x, np.float32)
        c, s = dtype.type(math.cos(self.yaw)), dtype.type(math.sin(self.yaw))
        dx, dy = x - dtype.type(self.x), y - dtype.type(self.y)
        # In place on the temporaries, as Rock.height_at.
        along = c * dx
        along += s * dy
        across = c * dy
        across -= s * dx
        for u, half in ((along, self.length / 2), (across, self.width / 2)):
            np.abs(u, out=u)
            np.subtract(dtype.type(half + self.edge / 2), u, out=u)
            u /= dtype.type(self.edge)
            _smoothstep(u, out=u)
        along *= dtype.type(self.height)
        along *= across
        return along


@dataclass(frozen=True, eq=False)
class Seabed:
    """A textured bottom: flat at ``depth`` metres, optional relief and raised obstacles.

    ``relief_amplitude`` bounds |relief| (metres); ``relief_wavelength`` is its typical horizontal
    scale; ``seed`` draws the relief's waves. ``texture`` defaults to ``euvp_texture()``.
    """

    depth: float = 2.0
    texture: SeabedTexture | None = None
    relief_amplitude: float = 0.0
    relief_wavelength: float = 1.0
    obstacles: tuple = ()
    markers: tuple = ()
    seed: int = 0
    _relief: np.ndarray | None = field(default=None, init=False, repr=False)
    _relief_step: float = field(default=1.0, init=False, repr=False)
    _bounds: np.ndarray | None = field(default=None, init=False, repr=False)  # 4 x n, by x_min
    _order: np.ndarray | None = field(default=None, init=False, repr=False)
    _widest: float = field(default=0.0, init=False, repr=False)
    _highest: float = field(default=0.0, init=False, repr=False)

    def __post_init__(self) -> None:
        require_positive("seabed depth", self.depth)
        require_non_negative("relief_amplitude", self.relief_amplitude)
        require_positive("relief_wavelength", self.relief_wavelength)
        obstacles = tuple(self.obstacles)
        for obstacle in obstacles:
            if not isinstance(obstacle, (Rock, Box)):
                raise RovlibError(f"obstacles must be Rock or Box objects, got {obstacle!r}")
        # The highest obstacle, found once: the renderer asks for ``shallowest`` on every ray
        # search, and a field of thousands of obstacles would otherwise be walked each time.
        object.__setattr__(self, "_highest", max((o.height for o in obstacles), default=0.0))
        if self._highest + self.relief_amplitude >= self.depth:
            raise RovlibError("obstacles and relief would reach the surface: make the seabed "
                              "depth larger than relief_amplitude plus the highest obstacle")
        texture = self.texture if self.texture is not None else euvp_texture()
        if not isinstance(texture, SeabedTexture):
            raise RovlibError(f"texture must be a SeabedTexture, got {type(texture).__name__}")
        if self.markers:
            texture = texture.with_markers(self.markers)
        object.__setattr__(self, "texture", texture)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "markers", tuple(self.markers))
        if obstacles:  # (x_min, x_max, y_min, y_max) of each, to skip the far ones at once
            bounds = np.array([o.bounds() for o in obstacles])
            order = np.argsort(bounds[:, 0], kind="stable")
            object.__setattr__(self, "_bounds", np.ascontiguousarray(bounds[order].T))
            object.__setattr__(self, "_order", order)
            object.__setattr__(self, "_widest", float(np.max(bounds[:, 1] - bounds[:, 0])))
        if self.relief_amplitude > 0:
            relief, step = _relief_grid(self.relief_amplitude, self.relief_wavelength,
                                        np.random.default_rng(self.seed))
            object.__setattr__(self, "_relief", relief)
            object.__setattr__(self, "_relief_step", step)

    @property
    def is_flat(self) -> bool:
        return self._relief is None and not self.obstacles

    @property
    def shallowest(self) -> float:
        """A depth no point of the bottom is above (metres): obstacles do not stack (max_i h_i)."""
        return self.depth - self.relief_amplitude - self._highest

    @property
    def deepest(self) -> float:
        """A depth no point of the bottom is below (metres)."""
        return self.depth + self.relief_amplitude

    @property
    def max_slope(self) -> float:
        """An upper bound of |grad D|."""
        return self.relief_slope + max((o.max_slope for o in self.obstacles), default=0.0)

    @property
    def relief_slope(self) -> float:
        """The largest |grad relief| (0 without relief); computed once."""
        if "_relief_slope" not in self.__dict__:
            slope = 0.0
            if self._relief is not None:
                gy, gx = np.gradient(self._relief.astype(np.float64), self._relief_step)
                slope = float(np.hypot(gx, gy).max())
            self.__dict__["_relief_slope"] = slope
        return self.__dict__["_relief_slope"]

    def depth_at(self, x, y) -> np.ndarray:
        """Depth of the bottom below the surface at world (x north, y east), float64 metres."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise RovlibError("seabed depth_at needs finite x and y")
        result = np.full(np.broadcast(x, y).shape, self.depth)
        if self._relief is not None:
            result += _bilinear_periodic(self._relief, x / self._relief_step,
                                         y / self._relief_step)
        return result - self.raised(x, y)

    def raised(self, x, y):
        """max_i h_i(x, y): how far obstacles lift the bottom (dtype of x kept)."""
        heights = np.zeros(np.broadcast(x, y).shape, np.result_type(x, np.float32))
        if not self.obstacles or heights.size == 0:
            return heights
        for obstacle in self.obstacles_near(np.min(x), np.max(x), np.min(y), np.max(y)):
            np.maximum(heights, obstacle.height_at(x, y), out=heights)
        return heights

    def obstacles_near(self, x_min, x_max, y_min, y_max) -> list:
        """The obstacles whose bounds overlap the rectangle (north x_min..x_max, east y_min..y_max),
        in their order."""
        if not self.obstacles:
            return []
        # The bounds are sorted by x_min, and none is wider than _widest: only those with
        # x_min in [x_min - _widest, x_max] can overlap (two binary searches, not a scan of a
        # field of thousands).
        first = np.searchsorted(self._bounds[0], x_min - self._widest, side="left")
        last = np.searchsorted(self._bounds[0], x_max, side="right")
        b = self._bounds[:, first:last]
        near = (b[1] >= x_min) & (b[2] <= y_max) & (b[3] >= y_min)
        return [self.obstacles[i] for i in np.sort(self._order[first:last][near])]

    def relief_fast(self, north: np.ndarray, east: np.ndarray, origin=(0.0, 0.0)) -> np.ndarray:
        """Relief at origin + (north, east), float32 2-D offsets, via cv2.remap (renderer's loop).

        The origin is reduced by the relief's period in float64, so the float32 maps stay small.
        """
        if self._relief is None:
            return np.zeros_like(north)
        n_rows, n_cols = self._relief.shape
        inverse = 1 / self._relief_step
        row0 = np.float32((origin[0] * inverse) % n_rows)
        col0 = np.float32((origin[1] * inverse) % n_cols)
        inverse = np.float32(inverse)
        # Rows of the grid are north; remap's first map is the column coordinate.
        return cv2.remap(self._relief, east * inverse + col0, north * inverse + row0,
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


def euvp_texture(texel_m: float = TEXEL_M, tiles: int = 18, seed: int = 0) -> SeabedTexture:
    """A seamless, periodic grey seabed mosaic from the 12 EUVP photographs (see module docstring).

    Period: ``tiles`` x 176 texels in each direction (1.584 m with the defaults).
    """
    texel_m = require_positive("texel_m", texel_m)
    if isinstance(tiles, bool) or int(tiles) != tiles or tiles < 2:
        raise RovlibError(f"tiles must be a whole number of at least 2, got {tiles!r}")
    key = (texel_m, int(tiles), int(seed))
    if key not in _texture_cache:
        _texture_cache.clear()  # one mosaic (38 MB) at a time
        _texture_cache[key] = SeabedTexture(_mosaic(int(tiles), np.random.default_rng(seed)),
                                            texel_m)
    return _texture_cache[key]


def sand_texture(seed: int = 0, size: int = 2048, texel_m: float = TEXEL_M) -> SeabedTexture:
    """Fine sand: a low-texture bottom, periodic (``size`` texels, 1.024 m with the defaults:
    a view from 0.6 m, 0.53 x 0.40 m of bottom, sees no repeat).

    Grain: white noise low-passed to a correlation length of about 1 mm (two texels), contrast
    (standard deviation) 0.025 on a mean albedo of 0.55; plus faint ripples (wavelength 7-9 cm,
    amplitude 0.02) and a patchiness of 0.015 over tens of centimetres. Every part is periodic
    on the texture's torus (wrapped filtering, lattice waves), so it tiles seamlessly. Such bottoms are where feature-based
    methods lose their features ("the method demands that distinctive image features are
    present", the paper's §5); the contrast here is about a fifth of the EUVP mosaic's.
    """
    size = _even_size(size)
    key = ("sand", int(seed), size, float(texel_m))
    if key not in _procedural_cache:
        rng = np.random.default_rng(seed)
        grain = _wrapped_blur(rng.standard_normal((size, size), np.float32), 2.0)
        coarse = size // 32  # patchiness: smooth noise on a coarse torus, upsampled seamlessly
        patches = _wrapped_blur(rng.standard_normal((coarse, coarse), np.float32), 6.0)
        patches = cv2.resize(cv2.copyMakeBorder(patches, 0, 1, 0, 1, cv2.BORDER_WRAP),
                             (size + 32, size + 32), interpolation=cv2.INTER_LINEAR)[:size, :size]
        grain, patches = grain / grain.std(), patches / patches.std()
        ripples = np.zeros((size, size), np.float32)
        index = np.arange(size)
        for _ in range(3):  # waves on the torus's lattice: seamless
            period_texels = rng.uniform(0.07, 0.09) / texel_m
            angle = rng.uniform(-0.4, 0.4)
            m = round(size / period_texels * math.cos(angle))
            n = round(size / period_texels * math.sin(angle))
            a = 2 * np.pi * m * index / size + rng.uniform(0, 2 * np.pi)
            b = 2 * np.pi * n * index / size
            # cos(a + b) = cos a cos b - sin a sin b: two outer products
            ripples += (np.outer(np.cos(a), np.cos(b)) - np.outer(np.sin(a), np.sin(b))) \
                .astype(np.float32) / 3
        albedo = np.float32(0.55) + np.float32(0.025) * grain + np.float32(0.02) * ripples \
            + np.float32(0.015) * patches
        _procedural_cache.clear()
        _procedural_cache[key] = SeabedTexture(np.clip(albedo, 0, 1).astype(np.float32), texel_m)
    return _procedural_cache[key]


def tiled_texture(seed: int = 0, tile_m: float = 0.125, tiles: int = 12, grout_m: float = 0.003,
                  texel_m: float = TEXEL_M) -> SeabedTexture:
    """A tiled swimming-pool floor: square tiles of ``tile_m`` (12.5 cm) in a square grid with
    dark grout lines ``grout_m`` wide, ``tiles`` per period (1.5 m with the defaults).

    Each tile has its own glaze albedo (0.68 +- 0.03) with a faint speckle (0.01); the grout is
    0.35, its edges anti-aliased over a texel. A repeating pattern with long straight edges: few
    corners, many look-alike matches along the grout lines (the aperture problem), the same view
    again one tile further on (a stereo or tracking match can be off by whole tiles).
    """
    texel_m = require_positive("texel_m", texel_m)
    pitch = tile_m / texel_m
    if abs(pitch - round(pitch)) > 1e-6 or round(pitch) < 8:
        raise RovlibError(f"tile_m {tile_m} m must be a whole number (>= 8) of texels of "
                          f"{texel_m} m")
    pitch = int(round(pitch))
    size = pitch * int(tiles)
    key = ("tiles", int(seed), size, pitch, float(grout_m), float(texel_m))
    if key not in _procedural_cache:
        rng = np.random.default_rng(seed)
        glaze = 0.68 + 0.03 * rng.standard_normal((tiles, tiles))
        index = np.arange(size) // pitch
        albedo = glaze[index[:, None], index[None, :]]
        albedo = albedo + 0.01 * rng.standard_normal((size, size))
        # distance (texels) of each texel centre from the nearest grout line's centre
        position = (np.arange(size) + 0.5) % pitch
        to_line = np.minimum(position, pitch - position)
        half = grout_m / texel_m / 2
        coverage = np.clip(half + 0.5 - to_line, 0, 1)  # 1 inside the grout, 0 outside
        grout = np.maximum(coverage[:, None], coverage[None, :])
        albedo = (1 - grout) * albedo + grout * 0.35
        _procedural_cache.clear()
        _procedural_cache[key] = SeabedTexture(np.clip(albedo, 0, 1).astype(np.float32), texel_m)
    return _procedural_cache[key]


def obstacle_field(seed: int = 0, north=(-8.0, 62.0), east=(-10.0, 10.0), pitch: float = 0.45,
                   height: tuple[float, float] = (0.03, 0.08)) -> tuple:
    """Rocks and boxes scattered over a region (metres, NED): one site per ``pitch`` square,
    jittered; each site holds a rock (half of them), a box (a quarter) or nothing.

    Rocks have radius 4-15 cm, boxes are 10-30 x 6-20 cm at any yaw with 1.5 cm edges; heights
    within ``height``. The default region holds every paper scenario flown from the origin at up
    to 0.3 m/s (rovlib.control.missions); outside it the bottom is free of obstacles.
    """
    require_positive("pitch", pitch)
    rng = np.random.default_rng(seed)
    low, high = height
    obstacles = []
    for x0 in np.arange(north[0], north[1], pitch):
        for y0 in np.arange(east[0], east[1], pitch):
            kind = rng.random()
            x = float(x0 + rng.uniform(0.2, 0.8) * pitch)
            y = float(y0 + rng.uniform(0.2, 0.8) * pitch)
            h = float(rng.uniform(low, high))
            if kind < 0.5:
                obstacles.append(Rock(x, y, radius=float(rng.uniform(0.04, 0.15)), height=h))
            elif kind < 0.75:
                obstacles.append(Box(x, y, length=float(rng.uniform(0.10, 0.30)),
                                     width=float(rng.uniform(0.06, 0.20)), height=h,
                                     yaw=float(rng.uniform(0, np.pi)), edge=0.015))
    return tuple(obstacles)


def _wrapped_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low pass of a periodic image (the torus: wrapped borders)."""
    pad = int(math.ceil(4 * sigma))
    wrapped = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_WRAP)
    return cv2.GaussianBlur(wrapped, (0, 0), sigma)[pad:-pad, pad:-pad]


def _even_size(size) -> int:
    if isinstance(size, bool) or int(size) != size or size < 128 or size % 64:
        raise RovlibError(f"texture size must be a multiple of 64 texels, at least 128, got "
                          f"{size!r}")
    return int(size)


_procedural_cache: dict = {}


def uniform_texture(albedo: float = 0.5, size: int = 512, texel_m: float = TEXEL_M) -> SeabedTexture:
    """A featureless bottom of one albedo (for radiometry and marker tests)."""
    if not 0 <= as_finite("albedo", albedo) <= 1:
        raise RovlibError(f"albedo must be within [0, 1], got {albedo!r}")
    return SeabedTexture(np.full((size, size), albedo, np.float32), texel_m)


_texture_cache: dict = {}


def _photos() -> list[np.ndarray]:
    folder = data_path("underwater_euvp", "raw")
    files = sorted(folder.glob("*.jpg"), key=lambda p: int(p.stem) if p.stem.isdigit() else 0)
    if not files:
        raise RovlibError(f"no photographs in {folder}")
    photos = []
    for path in files:
        gray = read_gray(path).astype(np.float32) / 255
        # Keep texture, drop the photos' haze gradients: high-pass, then local contrast normalisation.
        detail = gray - cv2.GaussianBlur(gray, (0, 0), 16)
        local = np.sqrt(cv2.GaussianBlur(detail * detail, (0, 0), 24))
        photos.append(detail / (0.5 * local + 0.5 * float(detail.std()) + 1e-3))
    return photos


def _mosaic(tiles: int, rng: np.random.Generator) -> np.ndarray:
    photos = _photos()
    size = TILE_SIZE
    ramp = np.sin(0.5 * np.pi * (np.arange(TILE_RAMP) + 0.5) / TILE_RAMP) ** 2
    window_1d = np.concatenate([ramp, np.ones(size - 2 * TILE_RAMP), ramp[::-1]])
    window = np.outer(window_1d, window_1d).astype(np.float32)
    period = tiles * TILE_PITCH
    total = np.zeros((period, period), np.float32)
    energy = np.zeros((period, period), np.float32)
    for row in range(tiles):
        for col in range(tiles):
            photo = photos[rng.integers(len(photos))]
            top, left = rng.integers(0, photo.shape[0] - size + 1, size=2)
            patch = photo[top:top + size, left:left + size]
            patch = np.rot90(patch, int(rng.integers(4)))
            if rng.integers(2):
                patch = patch[:, ::-1]
            patch = patch * np.float32(rng.uniform(0.8, 1.2))
            # Jittered grid: placements do not line up, yet every texel is covered.
            jitter_r, jitter_c = rng.integers(-TILE_JITTER, TILE_JITTER + 1, size=2)
            rows = (row * TILE_PITCH + jitter_r + np.arange(size)) % period
            cols = (col * TILE_PITCH + jitter_c + np.arange(size)) % period
            index = np.ix_(rows, cols)
            total[index] += window * patch
            energy[index] += window * window
    # Variance-preserving blend: sum w_i p_i / sqrt(sum w_i^2) keeps the contrast of
    # uncorrelated patches constant across the seams (a plain average would halve it there).
    mosaic = total / np.sqrt(energy)
    return np.clip(0.45 + 0.16 * mosaic, 0.02, 0.98).astype(np.float32)


def _relief_grid(amplitude: float, wavelength: float, rng: np.random.Generator):
    """Periodic relief on a grid: eight plane waves on the lattice of period 8 wavelengths."""
    period = 8 * wavelength
    n = 8 * RELIEF_SAMPLES
    step = period / n
    coordinate = np.arange(n) * step
    xx, yy = np.meshgrid(coordinate, coordinate, indexing="ij")  # rows north, columns east
    relief = np.zeros((n, n))
    for _ in range(8):
        # Integer lattice vectors with |k| near 8 give wavelengths near ``wavelength``.
        angle = rng.uniform(0, np.pi)
        radius = rng.uniform(5.5, 11.0)
        m, k = round(radius * math.cos(angle)), round(radius * math.sin(angle))
        if m == 0 and k == 0:
            m = 8
        phase = rng.uniform(0, 2 * np.pi)
        relief += rng.uniform(0.5, 1.0) * np.cos(2 * np.pi * (m * xx + k * yy) / period + phase)
    relief *= amplitude / np.abs(relief).max()
    return relief.astype(np.float32), step


def _bilinear_periodic(grid: np.ndarray, rows, cols) -> np.ndarray:
    """grid sampled at fractional (row, col), texel centres at whole numbers, wrapping around."""
    n_rows, n_cols = grid.shape
    r0, c0 = np.floor(rows), np.floor(cols)
    fr, fc = rows - r0, cols - c0
    r0 = r0.astype(np.int64) % n_rows
    c0 = c0.astype(np.int64) % n_cols
    r1, c1 = (r0 + 1) % n_rows, (c0 + 1) % n_cols
    g00, g01 = grid[r0, c0].astype(float), grid[r0, c1].astype(float)
    g10, g11 = grid[r1, c0].astype(float), grid[r1, c1].astype(float)
    return (1 - fr) * ((1 - fc) * g00 + fc * g01) + fr * ((1 - fc) * g10 + fc * g11)


def _smoothstep(u, out=None):
    """3 u^2 - 2 u^3 of u clipped to [0, 1] (``out``: in place)."""
    u = np.clip(u, 0, 1, out=out)
    square = u * u
    u *= -2
    u += 3
    u *= square
    return u
