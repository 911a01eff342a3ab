"""A downward stereo rig on the vehicle: what each distorted camera sees of the seabed, with truth.

Frames (docs/design.md, § Frames). World = NED (x north, y east, z down). Body = SNAME/Fossen
(x forward, y starboard, z down); the vehicle pose eta = (x, y, z, phi, theta, psi) gives
R_nb = R_zyx(phi, theta, psi) (Fossen 2011, eq. 2.18; ``rovlib.core.kinematics``) and the body origin's
position. Camera = OpenCV (x right, y down, z along the optical axis). The mount
(``rovlib.calibration.rig.Mount``) gives R_bc = ``rovlib.calibration.geometry.mount_rotation(tilt)`` (at zero tilt camera
x = body y, camera y = -body x, camera z = body z; a positive tilt pitches the optical axis forward)
and r_bc, the left camera's optical centre in the body frame (the lever arm). The right camera
follows from the calibration, x_r = R x_l + T: R_b,right = R_bc R^T, r_b,right = r_bc - R_bc R^T T.
World pose of a camera: R_wc = R_nb R_bc, p_wc = p_nb + R_nb r_bc.

Camera twist. For a body twist nu = (u, v, w, p, q, r) = (v_b, w_b), the camera's velocity in its own
frame is v_c = R_bc^T (v_b + w_b x r_bc), w_c = R_bc^T w_b (rigid-body transport; it does not depend
on eta, because nu is already body-fixed). This is the twist of the paper's eqs. (10)-(13) (camera
velocity, with the errata of docs/design.md, § Errata) that the vision pipeline estimates.

Geometry of rendering. Each pixel centre (u, v) of the distorted image is traced back through the
Brown-Conrady lens (``cv2.undistortPoints``, as ``rovlib.sim.chessboard`` does; cached per camera) to
the ray p(t) = p_wc + t R_wc (x, y, 1), so t is the depth Z along the optical axis. Over a flat bottom
the ray meets z = D at t = (D - p_z) / d_z, and the map from (x, y) to texture coordinates is one
homography (``cv2.perspectiveTransform``). Over relief or obstacles, rays on a coarse grid (every
8 px) are intersected first. A ray whose segment through the slab the bottom lies in can reach no
obstacle, over a relief whose slope times the ray's obliquity k is at most 0.5, meets the bottom
once: fixed-point steps t <- (D(p_x(t), p_y(t)) - p_z) / d_z from the base plane contract by k to
1e-7 m. The other rays are intersected robustly (linear search through the slab in steps about
12 mm deep, then regula falsi with the Illinois rule, after Policarpo et al. 2005, each ray until
a step moves its estimate less than 0.1 um), each obstacle evaluated only on the rays that can
reach it. The coarse t and texture coordinates are interpolated to every pixel (bilinear:
micrometres and 0.005 texel on the smooth relief); inside each obstacle's pixel rectangle (around
the coarse hits on its support) and in the half-block strips along the image border (beyond the
outermost coarse samples) t is refined by two fixed-point steps and the coordinates computed per pixel; the steps
converge where the bottom's slope times the ray's obliquity is below 1
(everywhere but the walls and silhouettes of obstacles, where about 1 % of the pixels in view of
one may see the other side of the edge; ``tests/test_sim_render.py`` checks the depth against a
brute-force ray march). The albedo is sampled with ``cv2.remap`` (bilinear, one
sample per pixel, wrapping with the texture's period) from the level of a texture pyramid whose texels
are at least 1/1.5 of the pixel footprint on the optical axis: level 0 (0.5 mm) up to 0.65 m, so the
whole 0.2-0.6 m working range sees the full-resolution texture.

Image formation (grey, after Jaffe 1990 / McGlamery 1980 as simplified by Akkaynak & Treibitz 2018):

    I = g [ rho E exp(-c r) + B_inf (1 - exp(-c r)) ] (*) G_sigma + n,   n ~ N(0, sigma_n^2)

with rho the albedo, r the range from the camera along the ray, c the beam attenuation, B_inf the
veiling light of an infinitely long line of sight, and the irradiance of the bottom

    E = E_ambient + sum_lamps P cos^m(beta) cos(i) exp(-c d) / d^2,

beta the angle off the lamp's beam axis, i the angle of incidence on the bottom, d the lamp-to-bottom
distance (P is the irradiance 1 m down the beam axis, in units of full scale). With
``Optics.vignetting`` n > 0 the bracket is multiplied by cos^n of the pixel's angle off the optical
axis (n = 4: the natural cos^4 fall-off of a lens; Ray, *Applied Photographic Optics*, 2002). G_sigma is a Gaussian
for defocus and forward scattering, sigma = hypot(blur_px, forward_scatter_px_per_m x mean range), and
n additive sensor noise in 8-bit digital numbers. The smooth factors E exp(-c r) and
B_inf (1 - exp(-c r)) are computed on the 8-px grid and interpolated, which is exact to a fraction
of a percent except across the walls of obstacles. Gain g is fixed, or set per frame so that the left
image's mean is ``target_level`` of full scale (auto exposure, shared by both cameras as on a
synchronised rig). The backscatter term ignores the lamps' geometry (its B_inf stands for the veil
they produce at this standoff), and noise is signal-independent: both are stated simplifications.

Timing within a frame (``StereoCamera(exposure_s=..., trigger_skew_s=...)``, both 0 by default;
``rovlib.sim.conditions`` sets them). Poses within a frame are the frame's pose carried by the body
twist held constant (``rovlib.core.kinematics.advance``). A late right trigger renders the right view,
lamps included, at the pose that much later. An exposure of T s centres on the frame's instant: the
albedo image is averaged over sub-exposure instants, each pixel shifted back along the image motion
d(tau) of the bottom point it sees (coarse-grid points projected through the lens at +-T/2, linear
in tau on each half), so the blur follows the true motion (longer where the bottom is near, along
circles in a turn), not a fixed kernel (``StereoCamera._motion_blur``; tested against the mean of
sub-exposure renders).

Laser scalers (optional, ``rovlib.calibration.rig.Lasers``). Two laser pointers parallel to the left optical axis start at the
left optical centre +-separation/2 along the left camera's x axis (the usual two-dot scaler of
inspection ROVs, the paper's "SLAM lasers" rig). Each beam is ray-cast to the bottom like the optical
axis; its spot is a Gaussian of 1/e^2 radius ``spot_radius_m`` (sigma = radius / 2) on the bottom's
tangent plane at the hit point, seen through each lens model (distortion included) on a small patch
of pixels around its projection, with radiance power exp(-c (l + r)) (l the beam's path in water, r
the range to the camera; a collimated beam does not spread, so there is no inverse square). It is
added to the linear image after auto exposure (the spot covers < 0.1 % of the frame; a real auto
exposure would dim the frame by a fraction of a percent) and before blur and noise, so it is blurred
like the rest and saturates near 255. Not modelled: the beams' glow in the water, occlusion of a spot
from the right camera by relief, speckle.

References: T. I. Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, Wiley 2011;
J. S. Jaffe, "Computer modeling and the design of optimal underwater imaging systems", IEEE J. Oceanic
Eng. 15(2), 1990; B. L. McGlamery, "A computer model for underwater camera systems", Proc. SPIE 208,
1980; D. Akkaynak & T. Treibitz, "A revised underwater image formation model", CVPR 2018;
F. Chaumette & S. Hutchinson, "Visual servo control I", IEEE RAM 13(4), 2006 (camera twist).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from rovlib.core import config
from rovlib.calibration.rectification import StereoCalibration, require_pinhole
from rovlib.core.errors import (RovlibError, as_finite, finite_vector, require_non_negative,
                           require_positive)
from rovlib.core.kinematics import advance, rotation_matrix, skew
from rovlib.calibration.rig import Lasers, Mount
from rovlib.sim.chessboard import cached_pixel_rays
from rovlib.sim.scene import TEXTURE_MARGIN, Seabed

BLOCK = 8              # pixels per side of the coarse grid (radiometry, first ray-bottom hits)
MAX_RANGE_M = 50.0     # rays meeting the bottom farther than this see open water
MARCH_STEPS = 16       # linear-search steps through the bottom's slab (relief, obstacles), at most
MARCH_STEP_M = 0.012   # ... each about this deep (at least 6 steps)
BISECT_STEPS = 8       # regula-falsi steps after the linear search, at most
CONVERGED_M = 1e-7     # ... a ray stops once its estimate moves less than this
REFINE_STEPS = 2       # full-resolution fixed-point steps
MAX_TEXELS_PER_PIXEL = 1.5  # beyond this, sample a coarser level of the texture pyramid
MAX_BLUR_SAMPLES = 64  # motion blur: sub-exposure samples per image, at most (about 1 per pixel)
_MIN_DZ = 1e-6


@dataclass(frozen=True)
class Lamp:
    """A lamp on the vehicle: position and beam axis in the body frame, power P (irradiance 1 m
    down the axis, fraction of full scale), beam cos^m fall-off."""

    position_m: tuple[float, float, float] = (0.1, 0.0, 0.0)
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    power: float = 0.1
    beam_exponent: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m",
                           tuple(finite_vector("lamp position_m", self.position_m, 3)))
        direction = finite_vector("lamp direction", self.direction, 3)
        norm = float(np.linalg.norm(direction))
        if norm < 1e-9:
            raise RovlibError("lamp direction must not be the zero vector")
        object.__setattr__(self, "direction", tuple(direction / norm))
        require_non_negative("lamp power", self.power)
        require_non_negative("lamp beam_exponent", self.beam_exponent)


@dataclass(frozen=True)
class Optics:
    """Water, light and sensor of the image-formation model (module docstring)."""

    attenuation_per_m: float = 0.0       # c, beam attenuation coefficient, 1/m
    backscatter: float = 0.0             # B_inf, veiling light at infinite range, fraction of full scale
    ambient: float = 1.0                 # irradiance of the bottom from above (daylight), any lamps add
    lamps: tuple = ()
    blur_px: float = 0.0                 # defocus and optics, Gaussian sigma in pixels
    forward_scatter_px_per_m: float = 0.0  # extra blur sigma per metre of (mean) range
    noise_dn: float = 0.0                # sensor noise standard deviation, 8-bit digital numbers
    gain: float = 1.0                    # fixed exposure gain (used unless auto_exposure)
    auto_exposure: bool = False
    target_level: float = 0.45           # auto exposure: left-image mean, fraction of full scale
    name: str = "custom"
    vignetting: float = 0.0              # n of the cos^n(off-axis angle) fall-off (4: natural)

    def __post_init__(self) -> None:
        require_non_negative("attenuation_per_m", self.attenuation_per_m)
        if not 0 <= as_finite("backscatter", self.backscatter) < 1:
            raise RovlibError(f"backscatter must be within [0, 1), got {self.backscatter!r}")
        require_non_negative("ambient", self.ambient)
        lamps = tuple(self.lamps)
        for lamp in lamps:
            if not isinstance(lamp, Lamp):
                raise RovlibError(f"lamps must be Lamp objects, got {lamp!r}")
        object.__setattr__(self, "lamps", lamps)
        if self.ambient == 0 and not any(lamp.power > 0 for lamp in lamps):
            raise RovlibError("optics has no light: give ambient > 0 or a lamp with power > 0")
        require_non_negative("blur_px", self.blur_px)
        require_non_negative("forward_scatter_px_per_m", self.forward_scatter_px_per_m)
        require_non_negative("noise_dn", self.noise_dn)
        require_positive("gain", self.gain)
        if not 0 < as_finite("target_level", self.target_level) < 1:
            raise RovlibError(f"target_level must be within (0, 1), got {self.target_level!r}")
        require_non_negative("vignetting", self.vignetting)


#: Geometry tests: the image is the albedo (x 255), nothing else.
CLEAR_WATER = Optics(name="clear water")

_ROV_LAMPS = (Lamp((0.12, -0.12, 0.0), (0.0, 0.0, 1.0), power=0.1, beam_exponent=2.0),
              Lamp((0.12, 0.12, 0.0), (0.0, 0.0, 1.0), power=0.1, beam_exponent=2.0))

#: A swimming pool (the paper's trials): clear water, daylight plus the vehicle's two lamps.
POOL = Optics(attenuation_per_m=0.3, backscatter=0.2, ambient=0.3, lamps=_ROV_LAMPS,
              blur_px=0.6, forward_scatter_px_per_m=0.5, noise_dn=2.0, auto_exposure=True,
              name="pool")

#: Coastal, turbid water: strong attenuation and veil, little daylight, more blur and noise.
TURBID = Optics(attenuation_per_m=1.6, backscatter=0.45, ambient=0.05, lamps=_ROV_LAMPS,
                blur_px=0.9, forward_scatter_px_per_m=2.0, noise_dn=3.0, auto_exposure=True,
                name="turbid")


@dataclass(frozen=True)
class CameraTwist:
    """A camera's own velocity in its own frame (OpenCV axes): v (m/s) and omega (rad/s)."""

    v: np.ndarray
    omega: np.ndarray

    @property
    def vector(self) -> np.ndarray:
        return np.concatenate([self.v, self.omega])


@dataclass(frozen=True, eq=False)
class RenderTruth:
    """Ground truth of one rendered stereo frame.

    Rotations are world <- camera, positions the optical centres in the world (NED, metres).
    ``depth`` is Z along the left optical axis for each pixel of the distorted left image (float32,
    metres; NaN where the pixel sees open water). ``distance_m`` is the distance from the left
    optical centre to the bottom along its optical axis. With lasers: ``laser_points`` (2 x 3, world)
    where the beams (``Lasers.origins`` order) meet the bottom, NaN rows for a beam that misses;
    ``laser_left_px`` and ``laser_right_px`` (2 x 2) their projections into the distorted images,
    NaN where a spot is out of view. None without lasers. ``exposure_s`` and ``trigger_skew_s``
    are the rig's (``StereoCamera``); with a skew, the right pose is the one at the later instant.
    """

    eta: np.ndarray
    left_rotation: np.ndarray
    left_position: np.ndarray
    right_rotation: np.ndarray
    right_position: np.ndarray
    depth: np.ndarray
    distance_m: float
    gain: float
    blur_px: tuple[float, float]
    laser_points: np.ndarray | None = None
    laser_left_px: np.ndarray | None = None
    laser_right_px: np.ndarray | None = None
    exposure_s: float = 0.0
    trigger_skew_s: float = 0.0


def camera_twist(nu, mount: Mount = Mount()) -> CameraTwist:
    """The left camera's twist in its own frame from the body twist nu = (u, v, w, p, q, r).

    v_c = R_bc^T (v_b + w_b x r_bc), w_c = R_bc^T w_b. Independent of eta (nu is body-fixed).
    """
    nu = finite_vector("nu", nu, 6)
    R_bc = mount.rotation
    omega_b = nu[3:]
    return CameraTwist(v=R_bc.T @ (nu[:3] + np.cross(omega_b, mount.position)),
                       omega=R_bc.T @ omega_b)


def simulated_calibration(baseline: float = config.STEREO_BASELINE_M,
                          image_size: tuple[int, int] = (config.IMAGE_WIDTH_PX,
                                                         config.IMAGE_HEIGHT_PX),
                          focal_px: float | None = None, distortion: float = 1.0,
                          misalignment: float = 1.0) -> StereoCalibration:
    """A consistent, rectified calibration of a simulated rig like the paper's.

    f = ``config.FOCAL_LENGTH_M / config.PIXEL_SIZE_M`` (864 px) unless given; mild barrel
    distortion (k1 about -0.12: 3.5 % at the corners) scaled by ``distortion``; small differences
    between the cameras (principal points a few px off centre, focal lengths 0.1-0.4 % apart, a
    0.5 degree relative rotation, T off the x axis by 1-1.5 % of the baseline) scaled by
    ``misalignment``. Rectification as ``rovlib.calibration.rectification`` does it (Bouguet, zero disparity at
    infinity, alpha 0). Use ``distortion=0, misalignment=0`` for an ideal rig. ``rms`` is 0.
    """
    baseline = require_positive("baseline", baseline)
    width, height = _image_size(image_size)
    f = config.FOCAL_LENGTH_M / config.PIXEL_SIZE_M if focal_px is None \
        else require_positive("focal_px", focal_px)
    k = require_non_negative("distortion", distortion)
    m = require_non_negative("misalignment", misalignment)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    K1 = np.array([[f, 0, cx + 3.0 * m], [0, f * (1 - 0.001 * m), cy - 2.0 * m], [0, 0, 1]])
    K2 = np.array([[f * (1 + 0.004 * m), 0, cx - 2.5 * m],
                   [0, f * (1 + 0.003 * m), cy + 3.0 * m], [0, 0, 1]])
    D1 = k * np.array([[-0.12, 0.06, 0.0005, -0.0003, 0.0]])
    D2 = k * np.array([[-0.11, 0.05, -0.0004, 0.0003, 0.0]])
    R = cv2.Rodrigues(np.radians([0.3, -0.4, 0.2]) * m)[0]
    T = np.array([[-baseline], [0.010 * baseline * m], [0.015 * baseline * m]])
    E = skew(T.ravel()) @ R
    F = np.linalg.inv(K2).T @ E @ np.linalg.inv(K1)
    F = F / F[2, 2]
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (width, height), R, T,
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    return StereoCalibration((width, height), K1, D1, K2, D2, R, T, E, F, R1, R2, P1, P2, Q, 0.0)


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


@dataclass
class _View:
    """What one camera saw: linear image (before blur, gain and noise), depth, mean range."""

    linear: np.ndarray
    depth: np.ndarray | None
    mean_range: float


def _plane(lens: _Lens, row: np.ndarray) -> np.ndarray:
    """row . (x, y, 1) at every pixel, float32, in one pass."""
    return cv2.addWeighted(lens.x, float(row[0]), lens.y, float(row[1]), float(row[2]))


class StereoCamera:
    """The simulated stereo rig on the vehicle, rendering ``seabed`` through ``optics``.

    ``render(eta)`` returns (left, right, truth): uint8 grey images of the calibration's size as
    the distorted cameras see them, and a ``RenderTruth``. Noise comes from ``seed`` (or the
    Generator passed to ``render``): two rigs built alike render alike.

    Timing within a frame (both 0 by default: an instantaneous, synchronised pair).
    ``exposure_s``: the shutter stays open that long, centred on the frame's instant, and the
    image is the mean over the exposure (motion blur; ``_motion_blur``). ``trigger_skew_s``: the
    right camera fires that much later than the left (``RenderTruth.right_*`` are its pose then).
    Either needs the body twist ``nu`` in ``render``: poses within the frame are η carried by ν
    held constant (``rovlib.core.kinematics.advance``).

    ``calibration`` is the rig's true geometry, the one rendered through. ``reported_calibration``
    is the one its user is given (the file beside a recording, the closed loop's); by default the
    same object. A simulated calibration error renders with the truth and reports another file.
    """

    def __init__(self, calibration: StereoCalibration, seabed: Seabed, mount: Mount = Mount(),
                 optics: Optics = POOL, seed: int | np.random.Generator = 0,
                 lasers: Lasers | None = None, exposure_s: float = 0.0,
                 trigger_skew_s: float = 0.0,
                 reported_calibration: StereoCalibration | None = None):
        _check_calibration(calibration)
        if reported_calibration is not None:
            _check_calibration(reported_calibration)
            if tuple(reported_calibration.image_size) != tuple(calibration.image_size):
                raise RovlibError("the reported calibration must be of the same image size as "
                                  "the true one")
        self.exposure_s = require_non_negative("exposure_s", exposure_s)
        self.trigger_skew_s = require_non_negative("trigger_skew_s", trigger_skew_s)
        if self.exposure_s > 1.0 or self.trigger_skew_s > 1.0:
            raise RovlibError("exposure_s and trigger_skew_s are fractions of a frame: at most 1 s")
        self.reported_calibration = calibration if reported_calibration is None \
            else reported_calibration
        if not isinstance(seabed, Seabed):
            raise RovlibError(f"seabed must be a Seabed, got {type(seabed).__name__}")
        if not isinstance(mount, Mount):
            raise RovlibError(f"mount must be a Mount, got {type(mount).__name__}")
        if not isinstance(optics, Optics):
            raise RovlibError(f"optics must be an Optics, got {type(optics).__name__}")
        if lasers is not None and not isinstance(lasers, Lasers):
            raise RovlibError(f"lasers must be a Lasers or None, got {type(lasers).__name__}")
        self.lasers = lasers
        self.calibration = calibration
        self.seabed = seabed
        self.mount = mount
        self.optics = optics
        if not isinstance(seed, np.random.Generator):
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise RovlibError(f"seed must be a non-negative whole number or a numpy "
                                  f"Generator, got {seed!r}")
            seed = np.random.default_rng(seed)
        self.rng = seed
        c = calibration
        size = tuple(int(v) for v in c.image_size)
        self._lenses = (_Lens(np.asarray(c.K1, float), np.asarray(c.D1, float), size),
                        _Lens(np.asarray(c.K2, float), np.asarray(c.D2, float), size))
        R, T = np.asarray(c.R, float), np.asarray(c.T, float).reshape(3)
        R_bl = mount.rotation
        self._body_poses = ((R_bl, mount.position),
                            (R_bl @ R.T, mount.position - R_bl @ (R.T @ T)))
        self._noise = np.empty((size[1], size[0]), np.float32)

    @property
    def image_size(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.calibration.image_size)

    def poses(self, eta) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """((R_wl, p_wl), (R_wr, p_wr)): world <- camera rotation and optical centre of each."""
        eta = finite_vector("eta", eta, 6)
        R_nb = rotation_matrix(*eta[3:])
        return tuple((R_nb @ R_bc, eta[:3] + R_nb @ r_bc) for R_bc, r_bc in self._body_poses)

    def twist(self, nu) -> CameraTwist:
        """The left camera's twist (``camera_twist`` with this rig's mount)."""
        return camera_twist(nu, self.mount)

    @property
    def timed(self) -> bool:
        """Whether rendering needs the body twist (an exposure time or a trigger skew)."""
        return self.exposure_s > 0 or self.trigger_skew_s > 0

    def render(self, eta, rng: np.random.Generator | None = None, timings: dict | None = None,
               nu=None):
        """Render the stereo pair at vehicle pose eta = (x, y, z, phi, theta, psi).

        Returns (left, right, truth). Pixels whose rays miss the bottom (horizon in view) show
        open water (B_inf) and have NaN depth. RovlibError if a camera is above the surface or
        inside the bottom, or if the left optical axis does not meet the bottom. Noise comes from
        ``rng`` if given, else the rig's own Generator. Stage times (s) are added to ``timings``.
        ``nu``, the body twist at eta, is needed (and only used) with an exposure time or a
        trigger skew (class docstring).
        """
        clock = _Clock(timings)
        eta = finite_vector("eta", eta, 6)
        rng = self.rng if rng is None else rng
        if not isinstance(rng, np.random.Generator):
            raise RovlibError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        eta_right = eta
        if self.timed:
            if nu is None:
                raise RovlibError("this rig has an exposure time or a trigger skew: render needs "
                                  "the body twist nu = (u, v, w, p, q, r) too")
            nu = finite_vector("nu", nu, 6)
            if self.trigger_skew_s > 0:
                eta_right = advance(eta, nu, self.trigger_skew_s)
        (R_wl, p_wl), (R_wr, p_wr) = self.poses(eta)
        if eta_right is not eta:
            R_wr, p_wr = self.poses(eta_right)[1]
        for side, position in (("left", p_wl), ("right", p_wr)):
            self._check_position(side, position, eta)
        distance = self._axis_distance(R_wl, p_wl, eta)
        clock.lap("truth")
        level = self._texture_level(distance)
        motion = (nu, self.exposure_s) if self.exposure_s > 0 else None
        views = [self._view("left", self._lenses[0], R_wl, p_wl, eta, clock, True, level,
                            motion and (0, eta, *motion)),
                 self._view("right", self._lenses[1], R_wr, p_wr, eta_right, clock, False, level,
                            motion and (1, eta_right, *motion))]
        optics = self.optics
        gain = optics.gain
        if optics.auto_exposure:
            mean_level = cv2.mean(views[0].linear)[0]
            gain = optics.target_level / mean_level if mean_level > 1e-6 else 1.0
        laser_truth = {}
        if self.lasers is not None:
            clock.lap("blur")  # the exposure, as without lasers
            laser_truth = self._draw_lasers(views, R_wl, p_wl, R_wr, p_wr)
            clock.lap("lasers")
        images, sigmas = [], []
        for view in views:
            sigma = math.hypot(optics.blur_px, optics.forward_scatter_px_per_m * view.mean_range)
            image = view.linear
            if sigma > 0.05:
                image = cv2.GaussianBlur(image, (0, 0), sigma)
            clock.lap("blur")
            if optics.noise_dn > 0:
                # OpenCV's generator is 4x faster than numpy's; reseeding its per-thread state
                # from our Generator keeps every render reproducible.
                cv2.setRNGSeed(int(rng.integers(2**31 - 1)))
                cv2.randn(self._noise, 0.0, float(optics.noise_dn))
                out = cv2.addWeighted(image, 255.0 * gain, self._noise, 1.0, 0.0, dtype=cv2.CV_8U)
            else:
                out = cv2.convertScaleAbs(image, alpha=255.0 * gain)
            clock.lap("noise")
            images.append(out)
            sigmas.append(sigma)
        truth = RenderTruth(eta=eta, left_rotation=R_wl, left_position=p_wl, right_rotation=R_wr,
                            right_position=p_wr, depth=views[0].depth, distance_m=distance,
                            gain=float(gain), blur_px=(sigmas[0], sigmas[1]),
                            exposure_s=self.exposure_s, trigger_skew_s=self.trigger_skew_s,
                            **laser_truth)
        return images[0], images[1], truth

    def _draw_lasers(self, views, R_wl, p_wl, R_wr, p_wr) -> dict:
        """Add both laser spots to both views' linear images; their truth (RenderTruth fields)."""
        lasers = self.lasers
        direction = R_wl[:, 2].reshape(3, 1)
        points, lengths = np.full((2, 3), np.nan), np.full(2, np.nan)
        for i, offset in enumerate(lasers.origins):
            origin = p_wl + R_wl @ offset
            t = _intersect_exact(self.seabed, origin, direction)[0]
            if np.isfinite(t):
                points[i], lengths[i] = origin + t * direction[:, 0], t
        c = self.calibration
        pixels = []
        for view, lens, K, D, (R_wc, p_wc) in zip(views, self._lenses, (c.K1, c.K2), (c.D1, c.D2),
                                                  ((R_wl, p_wl), (R_wr, p_wr))):
            pixels.append(np.array([self._draw_spot(view.linear, lens, K, D, R_wc, p_wc, point,
                                                    length)
                                    for point, length in zip(points, lengths)]))
        return {"laser_points": points, "laser_left_px": pixels[0], "laser_right_px": pixels[1]}

    def _draw_spot(self, linear, lens: _Lens, K, D, R_wc, p_wc, point, beam_length) -> np.ndarray:
        """Add one spot to ``linear`` on a small patch; its distorted pixel (NaN out of view)."""
        nowhere = np.full(2, np.nan)
        if not np.all(np.isfinite(point)):
            return nowhere
        P = R_wc.T @ (point - p_wc)
        if P[2] <= _MIN_DZ:
            return nowhere
        K, D = np.asarray(K, float), np.asarray(D, float)
        pixel = cv2.projectPoints(P.reshape(1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0].ravel()
        height, width = linear.shape
        sigma = 0.5 * self.lasers.spot_radius_m
        # 4 sigma of the spot, at the depth of its nearest point, bounds its image (plus blur).
        half = min(200, math.ceil(4 * sigma * K[0, 0] / max(P[2] - 4 * sigma, 1e-3)) + 2)
        u0, v0 = int(round(pixel[0])), int(round(pixel[1]))
        rows = slice(max(0, v0 - half), min(height, v0 + half + 1))
        cols = slice(max(0, u0 - half), min(width, u0 + half + 1))
        if rows.start < rows.stop and cols.start < cols.stop:
            x, y = lens.x[rows, cols].astype(np.float64), lens.y[rows, cols].astype(np.float64)
            rays = R_wc[:, 0, None, None] * x + R_wc[:, 1, None, None] * y \
                + R_wc[:, 2, None, None]
            # Each pixel sees the bottom's tangent plane at the spot (exact on a flat bottom).
            normal = _up_normal(self.seabed, point.reshape(3, 1)).ravel()
            denominator = np.einsum("i,ihw->hw", normal, rays)
            t = np.where(denominator < -_MIN_DZ,
                         float(normal @ (point - p_wc)) / np.minimum(denominator, -_MIN_DZ), -1.0)
            seen = rays * t - (point - p_wc).reshape(3, 1, 1)
            radius2 = np.einsum("ihw,ihw->hw", seen, seen)
            path = beam_length + float(np.linalg.norm(point - p_wc))
            peak = self.lasers.power * math.exp(-self.optics.attenuation_per_m * path)
            spot = np.where(t > 0, peak * np.exp(-radius2 / (2 * sigma**2)), 0.0)
            linear[rows, cols] += spot.astype(np.float32)
        inside = -0.5 <= pixel[0] <= width - 0.5 and -0.5 <= pixel[1] <= height - 0.5
        return pixel if inside else nowhere

    def _texture_level(self, distance: float) -> int:
        """Pyramid level whose texels are at least 1/MAX_TEXELS_PER_PIXEL of a pixel on the axis.

        One bilinear sample per pixel is fine while a pixel covers at most 1.5 texels (up to
        0.65 m with the default 0.5 mm texels); farther away a coarser level avoids aliasing.
        Both cameras use the left camera's level, so the pair stays consistent.
        """
        texture = self.seabed.texture
        footprint = distance / (float(self.calibration.K1[0, 0]) * texture.texel_m)
        if footprint <= MAX_TEXELS_PER_PIXEL:
            return 0
        return min(texture.levels - 1, math.ceil(math.log2(footprint / MAX_TEXELS_PER_PIXEL)))

    # --- geometry -----------------------------------------------------------------------------

    def _check_position(self, side: str, position: np.ndarray, eta: np.ndarray) -> None:
        if position[2] < 0:
            raise RovlibError(f"the {side} camera is {-position[2]:.3f} m above the water surface "
                              f"at eta={_fmt(eta)}: the simulator renders underwater only")
        bottom = float(self.seabed.depth_at(position[0], position[1]))
        if position[2] >= bottom:
            raise RovlibError(f"the {side} camera is {position[2] - bottom:.3f} m below the seabed "
                              f"at x={position[0]:.3f}, y={position[1]:.3f} (eta={_fmt(eta)}): "
                              "the pose puts it inside the bottom")

    def _axis_distance(self, R_wc: np.ndarray, p_wc: np.ndarray, eta: np.ndarray) -> float:
        direction = R_wc[:, 2].reshape(3, 1)
        t = _intersect_exact(self.seabed, p_wc, direction)[0]
        if not np.isfinite(t):
            raise RovlibError(f"the left camera's optical axis does not meet the bottom within "
                              f"{MAX_RANGE_M:g} m at eta={_fmt(eta)}: the view sees no bottom")
        return float(t)

    def _view(self, side: str, lens: _Lens, R_wc, p_wc, eta, clock: _Clock,
              need_depth: bool, level: int, motion=None) -> _View:
        seabed, optics = self.seabed, self.optics
        texture = seabed.texture
        padded, texel_m = texture.padded_u16(level)
        inverse_texel = 1.0 / texel_m
        height, width = lens.x.shape

        # Coarse grid: rays, their hits, radiometry.
        coarse_dir = np.einsum("ij,jhw->ihw", R_wc[:, :2], lens.coarse_xy) \
            + R_wc[:, 2].reshape(3, 1, 1)
        if seabed.is_flat:
            h = seabed.depth - p_wc[2]
            with np.errstate(divide="ignore"):
                t_coarse = np.where(coarse_dir[2] > _MIN_DZ, h / coarse_dir[2], np.inf)
        else:
            t_coarse = _intersect_coarse(seabed, p_wc, coarse_dir)
        t_coarse[t_coarse > MAX_RANGE_M] = np.inf
        coarse_hit = np.isfinite(t_coarse)
        if not coarse_hit.any() and seabed.is_flat:
            raise RovlibError(f"no pixel of the {side} camera sees the bottom at eta={_fmt(eta)}")
        # Texture offsets reduced by the period in float64 (float32 maps stay small and exact) and
        # placed so that the view falls inside the padded texture, off remap's slow border path.
        north, east, _ = _coarse_points(np.zeros(3), coarse_dir, t_coarse)
        offset_row = _texture_offset(p_wc[0], north, texel_m, padded.shape[0] - TEXTURE_MARGIN,
                                     padded.shape[0])
        offset_col = _texture_offset(p_wc[1], east, texel_m, padded.shape[1] - TEXTURE_MARGIN,
                                     padded.shape[1])
        clock.lap("rays")

        # Full resolution: depth Z = t and texture coordinates of every pixel.
        miss = None
        if seabed.is_flat:
            h = seabed.depth - p_wc[2]
            border_dz = lens.border @ R_wc[2, :2] + R_wc[2, 2]
            w_row = R_wc[2]
            # Texture coordinates are a homography of (x, y): (a.(x,y,1)) / (w.(x,y,1)), w = R_wc[2].
            dz = _plane(lens, w_row)
            inverse_dz = cv2.divide(1.0, dz)
            map_col = cv2.multiply(_plane(lens, offset_col * w_row
                                          + h * inverse_texel * R_wc[1]), inverse_dz)
            map_row = cv2.multiply(_plane(lens, offset_row * w_row
                                          + h * inverse_texel * R_wc[0]), inverse_dz)
            depth = None
            border_miss = border_dz.min() <= _MIN_DZ or h / border_dz.min() > MAX_RANGE_M
            if need_depth or border_miss:
                depth = inverse_dz * np.float32(h)
                if border_miss:  # else every ray meets the floor (extremes lie on the border)
                    miss = (dz <= _MIN_DZ) | (depth > MAX_RANGE_M)
            clock.lap("rays")
            albedo = cv2.remap(padded, map_col, map_row, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_WRAP)
        else:
            t_fill = np.where(coarse_hit, t_coarse, np.nan)
            if not coarse_hit.any():
                raise RovlibError(f"no pixel of the {side} camera sees the bottom at "
                                  f"eta={_fmt(eta)}")
            t_fill = _fill_nan(t_fill).astype(np.float32)
            t = cv2.resize(t_fill, (width, height), interpolation=cv2.INTER_LINEAR)
            hits = _coarse_points(p_wc, coarse_dir, t_coarse)
            crops = _obstacle_crops(seabed, hits, (height, width))
            # The coarse hits are converged; between them the smooth relief is bilinear to well
            # under a texel, and so are the texture coordinates. Only where an obstacle is in
            # view are steps taken, and the coordinates computed, at every pixel.
            t64 = t_fill.astype(np.float64)
            map_col = cv2.resize((t64 * coarse_dir[1] * inverse_texel + offset_col)
                                 .astype(np.float32), (width, height),
                                 interpolation=cv2.INTER_LINEAR)
            map_row = cv2.resize((t64 * coarse_dir[0] * inverse_texel + offset_row)
                                 .astype(np.float32), (width, height),
                                 interpolation=cv2.INTER_LINEAR)
            # Beyond the outermost coarse samples (half a block at each border) interpolation
            # would hold the values constant: the border strips are refined like the crops.
            strips = _border_strips(t.shape, t_fill.shape)
            for rows, cols, dxc, dyc in _refine_crops(seabed, p_wc, t, lens, R_wc,
                                                      crops + strips):
                tc = t[rows, cols]
                map_col[rows, cols] = cv2.multiply(tc, dyc, scale=inverse_texel) \
                    + np.float32(offset_col)
                map_row[rows, cols] = cv2.multiply(tc, dxc, scale=inverse_texel) \
                    + np.float32(offset_row)
            depth = t
            border_dz = lens.border @ R_wc[2, :2] + R_wc[2, 2]
            if coarse_hit.all() and border_dz.min() > _MIN_DZ:
                # Every ray points down (d_z is linear in (x, y): its least value is on the
                # border) and, outside the crops, t is interpolated between positive hits
                # nearer than MAX_RANGE_M: only the refined crops can hold a miss.
                miss = None
                for _, rows, cols in crops:
                    part = t[rows, cols]
                    bad = ~(part > 0) | (part > MAX_RANGE_M)
                    if bad.any():
                        miss = np.zeros(t.shape, bool) if miss is None else miss
                        miss[rows, cols] |= bad
            else:
                miss = (_plane(lens, R_wc[2]) <= _MIN_DZ) | ~(depth > 0) | (depth > MAX_RANGE_M)
            clock.lap("rays")
            albedo = cv2.remap(padded, map_col, map_row, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_WRAP)
        clock.lap("texture")
        if motion is not None:
            albedo = self._motion_blur(albedo, lens, p_wc, coarse_dir, t_coarse, *motion)
            clock.lap("motion blur")

        signal, veil, mean_range = self._radiometry(p_wc, coarse_dir, t_coarse, lens, eta)
        linear = cv2.resize(signal, (width, height), interpolation=cv2.INTER_LINEAR)
        linear = cv2.multiply(albedo, linear, scale=1 / 65535, dtype=cv2.CV_32F)
        if optics.backscatter > 0:
            linear = cv2.add(linear, cv2.resize(veil, (width, height),
                                                interpolation=cv2.INTER_LINEAR))
        if miss is not None and miss.any():
            if miss.all():
                raise RovlibError(f"no pixel of the {side} camera sees the bottom at "
                                  f"eta={_fmt(eta)}")
            linear[miss] = optics.backscatter
            depth = depth.copy()
            depth[miss] = np.nan
        if not need_depth:
            depth = None
        clock.lap("radiometry")
        return _View(linear=linear, depth=depth, mean_range=mean_range)

    def _motion_blur(self, albedo, lens: _Lens, p_wc, coarse_dir, t_coarse, index: int, eta,
                     nu, exposure: float) -> np.ndarray:
        """The albedo image averaged over the exposure [-T/2, T/2] around the frame's instant.

        The bottom point seen at pixel p at the instant moves in the image by d(τ) at time τ:
        the coarse grid's bottom points (this view's hits, t_coarse) are projected through the
        lens (distortion included) at the poses η advanced by ν τ for τ = ±T/2 and at τ = 0;
        d is interpolated to every pixel, linear in τ on each half of the exposure (so a turn's
        curved path is followed to second order). The mean over K sub-exposure instants
        (midpoint rule, K about the path length in pixels, at most ``MAX_BLUR_SAMPLES``) of the
        albedo image at p - d(τ) is the image of a shutter open over T (to first order in the
        flow's variation along the path). Only the albedo is blurred: the lamps and the water
        move with the camera, so their smooth factors hardly change within 20 ms. Not modelled:
        bottom newly uncovered within the exposure at the image border (the border is
        replicated) and behind obstacle walls; laser spots (drawn after).
        """
        hit = np.isfinite(t_coarse)
        t = np.where(hit, t_coarse, np.max(t_coarse[hit]) if hit.any() else 1.0)
        points = (p_wc.reshape(3, 1, 1) + coarse_dir * t).reshape(3, -1).T
        coarse_shape = t.shape

        def pixels(tau: float) -> np.ndarray:
            R_wc, p_c = self.poses(advance(eta, nu, tau))[index]
            local = (points - p_c) @ R_wc  # R_wc^T (X - p) per row
            local[:, 2] = np.maximum(local[:, 2], 1e-3)
            projected = cv2.projectPoints(local.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                          lens.K, lens.D)[0]
            return projected.reshape(*coarse_shape, 2)

        here = pixels(0.0)
        width, height = lens.size
        later = (pixels(exposure / 2) - here).astype(np.float32)
        earlier = (pixels(-exposure / 2) - here).astype(np.float32)
        # the longest path in pixels (bilinear upsampling exceeds no coarse value)
        path = float(np.hypot(later[..., 0], later[..., 1]).max()
                     + np.hypot(earlier[..., 0], earlier[..., 1]).max())
        if path < 0.05:
            return albedo
        samples = int(min(MAX_BLUR_SAMPLES, max(1, math.ceil(path))))
        later = cv2.resize(later, (width, height), interpolation=cv2.INTER_LINEAR)
        earlier = cv2.resize(earlier, (width, height), interpolation=cv2.INTER_LINEAR)
        grid = lens.grid
        total = np.zeros((height, width), np.float32)
        for k in range(samples):
            s = -1.0 + 2.0 * (k + 0.5) / samples  # tau / (T/2)
            shift = later if s > 0 else earlier
            where = cv2.scaleAdd(shift, -abs(s), grid)  # p - d(tau), both coordinates at once
            sample = cv2.remap(albedo, where, None, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
            cv2.accumulate(sample, total)
        return total * np.float32(1.0 / samples)

    def _radiometry(self, p_wc, coarse_dir, t_coarse, lens: _Lens, eta):
        """E exp(-c r) and B_inf (1 - exp(-c r)) on the coarse grid (float32), mean range."""
        optics, seabed = self.optics, self.seabed
        hit = np.isfinite(t_coarse)
        t = np.where(hit, t_coarse, 0.0)
        rng_m = t * lens.coarse_norm
        c = optics.attenuation_per_m
        transmission = np.where(hit, np.exp(-c * rng_m), 0.0)
        irradiance = np.full(t.shape, optics.ambient)
        if optics.lamps:
            points = p_wc.reshape(3, 1, 1) + coarse_dir * t
            normal = _up_normal_fast(seabed, points, p_wc)
            R_nb = rotation_matrix(*eta[3:])
            for lamp in optics.lamps:
                if lamp.power <= 0:
                    continue
                source = eta[:3] + R_nb @ np.array(lamp.position_m)
                axis = R_nb @ np.array(lamp.direction)
                ray = points - source.reshape(3, 1, 1)
                d = np.maximum(np.sqrt(np.einsum("ihw,ihw->hw", ray, ray)), 1e-3)
                cos_beam = np.maximum(np.einsum("i,ihw->hw", axis, ray) / d, 0.0)
                cos_incidence = np.maximum(-np.einsum("ihw,ihw->hw", normal, ray) / d, 0.0)
                irradiance = irradiance + lamp.power * cos_beam ** lamp.beam_exponent \
                    * cos_incidence * np.exp(-c * d) / d**2
        signal = np.where(hit, irradiance * transmission, 0.0)
        veil = optics.backscatter * (1.0 - transmission)
        if optics.vignetting > 0:  # the lens passes cos^n of the light off its axis
            falloff = lens.coarse_norm ** -optics.vignetting
            signal, veil = signal * falloff, veil * falloff
        signal, veil = signal.astype(np.float32), veil.astype(np.float32)
        mean_range = float(rng_m[hit].mean()) if hit.any() else MAX_RANGE_M
        return signal, veil, mean_range


# --- intersection helpers --------------------------------------------------------------------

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


def _texture_offset(position: float, local: np.ndarray, texel_m: float, period: int,
                    padded_size: int) -> float:
    """Texel coordinate of ``position`` modulo the period, shifted by one period if that keeps
    the view's coordinates (``local`` metres from the camera, coarse grid) inside the padding."""
    offset = (position / texel_m) % period
    if local.size:
        low = offset + local.min() / texel_m - 2 * BLOCK
        high = offset + local.max() / texel_m + 2 * BLOCK
        if low < 0 and high + period < padded_size - 1:
            offset += period
    return offset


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


# --- validation and small helpers ------------------------------------------------------------

def _check_calibration(calibration) -> None:
    if not isinstance(calibration, StereoCalibration):
        raise RovlibError(f"calibration must be a StereoCalibration, got "
                          f"{type(calibration).__name__}")
    require_pinhole(calibration, "the simulator (it renders Brown lenses)")
    _image_size(calibration.image_size, "calibration image_size")
    for name in ("K1", "K2"):
        K = np.asarray(getattr(calibration, name), float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise RovlibError(f"calibration {name} must be a finite 3x3 camera matrix, "
                              f"got shape {K.shape}")
        if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0, 0, 1]):
            raise RovlibError(f"calibration {name} must have positive fx, fy and last row 0 0 1")
    for name in ("D1", "D2"):
        D = np.asarray(getattr(calibration, name), float)
        if D.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(D)):
            raise RovlibError(f"calibration {name} must hold 4, 5, 8, 12 or 14 finite distortion "
                              f"coefficients, got shape {D.shape}")
    R = np.asarray(calibration.R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3),
                                                                        atol=1e-6) \
            or np.linalg.det(R) < 0:
        raise RovlibError(f"calibration R must be a 3x3 rotation matrix, got shape {R.shape}")
    T = np.asarray(calibration.T, float)
    if T.size != 3 or not np.all(np.isfinite(T)) or np.linalg.norm(T) <= 0:
        raise RovlibError(f"calibration T must be a non-zero 3-vector (metres), got shape {T.shape}")


def _image_size(size, name: str = "image_size") -> tuple[int, int]:
    try:
        width, height = size
    except (TypeError, ValueError):
        raise RovlibError(f"{name} must be (width, height), got {size!r}") from None
    for value in (width, height):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) \
                or int(value) != value or value < 2:
            raise RovlibError(f"{name} must be two whole numbers of pixels >= 2, got {size!r}")
    return int(width), int(height)


def _fmt(eta: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in eta) + "]"


@dataclass
class _Clock:
    timings: dict | None
    start: float = field(default_factory=time.perf_counter)

    def lap(self, stage: str) -> None:
        if self.timings is None:
            return
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + now - self.start
        self.start = now
