"""Stereo-rig geometry: how much of the bottom two views share, and how well the rig measures depth.

Paper §2.3.5, Figs 5–8 and eq. (7). The paper asks two things of a downward stereo rig on an ROV
flying at distance h over a flat bottom:

* stereo overlap (Fig. 5): at least 75 % of the left image shows bottom that the right camera sees
  too, so that features found on the left have a counterpart on the same row on the right;
* frame-to-frame overlap (Fig. 6): at least 75 % of a left frame shows bottom that the next left
  frame sees too, after the vehicle has moved v / rate forward, so that features can be tracked.

Both cameras may be pitched forward by the mount angle alpha (Figs 7–8).

Model. A pinhole camera (principal point at the image centre, square pixels, focal length
f_px = f / pixel size in pixels) above a flat bottom, vehicle level. Frames as in docs/design.md,
§ Frames: body = x forward, y starboard, z down; camera = OpenCV (x right, y down, z optical axis).
With alpha = 0 the optical axis points straight down, image x points to starboard (the baseline
direction) and image y points aft, so forward motion moves the scene along the image's 576-pixel
side. A positive alpha turns the optical axis forward about the body y axis. The bottom seen by a
camera is the quadrilateral where the rays through the four image corners meet the bottom; the part
seen by both views is the intersection of two such quadrilaterals, one shifted by the baseline
(across) or by v / rate (along).

Overlap is measured as the share of a view's footprint area that the other view sees too
(``measure="ground"``, the default: it reproduces the paper's Fig. 8, see notebook 03_rig_geometry,
and is the same for both views). ``measure="image"`` gives the share of the first view's pixels
instead, which is what features detected in that image care about; it differs once the cameras are
tilted, because the near bottom fills more pixels than the far bottom. With alpha = 0 the two agree and reduce to 1 - b f_px / (h W) and 1 - (v / rate)
f_px / (h H). For a convex footprint the shared region shrinks monotonically as the shift grows, and
by similar triangles the overlap depends only on shift / h: so each requirement fixes one critical
ratio, and the largest baseline, highest speed, lowest rate or smallest distance follow from it.

Depth uncertainty, eq. (7): R = r Z^2 / (f b - r Z), the depth change when the disparity of a point
at depth Z = b f / d (eq. 6) is one pixel smaller than true. One pixel larger gives
r Z^2 / (f b + r Z). Reference for eq. (7): the paper's [68]; for the camera model, Hartley and
Zisserman, Multiple View Geometry, 2nd ed., ch. 6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import brentq

from rovlib.core import config
from rovlib.core.errors import RovlibError, as_finite, require_non_negative, require_positive


Direction = Literal["across", "along"]
Measure = Literal["image", "ground"]


# Fields of view the overlap geometry holds for: below 0.1 deg the footprint is too small for
# floating point, above 170 deg the corner rays run along the bottom
FIELD_OF_VIEW_DEG = (0.1, 170.0)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with square pixels and its principal point at the image centre."""

    width_px: int
    height_px: int
    focal_length_m: float
    pixel_size_m: float

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value <= 0:
                raise RovlibError(f"{name} must be a positive whole number of pixels, got {value!r}")
        require_positive("focal_length_m (focal length)", self.focal_length_m)
        require_positive("pixel_size_m (pixel size)", self.pixel_size_m)
        low, high = FIELD_OF_VIEW_DEG
        widest = math.degrees(2 * math.atan(max(self.width_px, self.height_px) / 2 / self.f_px))
        narrowest = math.degrees(2 * math.atan(min(self.width_px, self.height_px) / 2 /
                                                self.f_px))
        if not (narrowest >= low and widest <= high):  # NaN too: an f_px of inf or 0
            raise RovlibError(f"a focal length of {self.focal_length_m * 1e3:g} mm with "
                              f"{self.pixel_size_m * 1e6:g} um pixels gives a field of view of "
                              f"{narrowest:.3g}-{widest:.3g} deg; the overlaps are computed for "
                              f"{low:g}-{high:g} deg")

    @property
    def f_px(self) -> float:
        """Focal length in pixels, f / pixel size: the only optical number the overlaps depend on."""
        return self.focal_length_m / self.pixel_size_m

    @property
    def sensor_size_m(self) -> tuple[float, float]:
        return self.width_px * self.pixel_size_m, self.height_px * self.pixel_size_m

    @property
    def field_of_view_rad(self) -> tuple[float, float]:
        """Full horizontal and vertical angles of view."""
        return (2 * math.atan(self.width_px / (2 * self.f_px)),
                2 * math.atan(self.height_px / (2 * self.f_px)))

    @property
    def intrinsics(self) -> np.ndarray:
        """K with the principal point at the image centre (pixel edges at 0 and width)."""
        return np.array([[self.f_px, 0.0, self.width_px / 2],
                         [0.0, self.f_px, self.height_px / 2],
                         [0.0, 0.0, 1.0]])

    def describe(self) -> str:
        hfov, vfov = np.degrees(self.field_of_view_rad)
        return (f"{self.width_px}x{self.height_px} px, f = {self.focal_length_m * 1e3:.2f} mm, "
                f"pixel {self.pixel_size_m * 1e6:.2f} um (f = {self.f_px:.0f} px, "
                f"field of view {hfov:.1f} x {vfov:.1f} deg)")


def paper_camera() -> Camera:
    """The paper's 768x576 camera as reconstructed in ``rovlib.core.config`` (f = 864 px)."""
    return Camera(config.IMAGE_WIDTH_PX, config.IMAGE_HEIGHT_PX,
                  config.FOCAL_LENGTH_M, config.PIXEL_SIZE_M)


def mount_rotation(tilt_rad: float) -> np.ndarray:
    """Rotation from the camera frame to the body frame for a camera pitched forward by ``tilt_rad``.

    Columns are the camera axes in body coordinates. At zero tilt: camera x = body y (starboard),
    camera y = -body x (aft), camera z = body z (down).
    """
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    pitch_forward = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    looking_down = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return pitch_forward @ looking_down


def footprint(camera: Camera, distance: float, tilt_rad: float = 0.0) -> np.ndarray:
    """Corners (4x2, body x forward and y starboard, metres) of the bottom a camera sees.

    The camera is at the origin, ``distance`` above a flat bottom, pitched forward by ``tilt_rad``.
    Corners are in image order: top-left, top-right, bottom-right, bottom-left.
    """
    distance = require_positive("distance from the bottom", distance)
    rays = _corner_rays(camera, tilt_rad)
    return rays[:, :2] * (distance / rays[:, 2:3])


def overlap(camera: Camera, distance: float, shift: float, direction: Direction,
            tilt_rad: float = 0.0, measure: Measure = "ground") -> float:
    """Share of the first view's image (or footprint) also seen by a second, shifted view.

    ``direction="across"``: the second camera is ``shift`` metres to starboard (stereo baseline).
    ``direction="along"``: the second view is ``shift`` metres further forward (the next frame).
    A negative shift puts the second view to port or aft: with ``measure="image"`` that gives the
    share of the *second* view's image seen by the first. Both views share the mount tilt; the
    vehicle is level above a flat bottom.
    """
    distance = require_positive("distance from the bottom", distance)
    shift = as_finite("shift between views", shift)
    return _overlap_at_unit_distance(camera, shift / distance, direction, tilt_rad, measure)


def stereo_overlap(camera: Camera, distance: float, baseline: float, tilt_rad: float = 0.0,
                   measure: Measure = "ground") -> float:
    """Fig. 5 / 8: share of the left image whose bottom the right camera sees too."""
    baseline = require_non_negative("baseline", baseline)
    return overlap(camera, distance, baseline, "across", tilt_rad, measure)


def frame_overlap(camera: Camera, distance: float, speed: float, rate_hz: float,
                  tilt_rad: float = 0.0, measure: Measure = "ground") -> float:
    """Fig. 6 / 8: share of a left frame whose bottom the next left frame sees too."""
    speed = require_non_negative("speed", speed)
    rate_hz = require_positive("frame rate", rate_hz)
    return overlap(camera, distance, speed / rate_hz, "along", tilt_rad, measure)


def critical_ratio(camera: Camera, direction: Direction, tilt_rad: float = 0.0,
                   required: float = config.REQUIRED_OVERLAP, measure: Measure = "ground") -> float:
    """The largest shift / distance that keeps at least ``required`` overlap.

    Since overlap depends on shift / distance alone and falls as it grows, this one number answers
    every design question: max baseline = ratio x h, max speed = ratio x h x rate, min distance =
    shift / ratio.
    """
    if not 0 < required < 1:
        raise RovlibError(f"required overlap must be between 0 and 1 (exclusive), got {required!r}")
    _corner_rays(camera, tilt_rad)  # fail early, and clearly, if the camera sees the horizon

    def excess(ratio: float) -> float:
        return _overlap_at_unit_distance(camera, ratio, direction, tilt_rad, measure) - required

    upper = 1.0
    while excess(upper) > 0:  # the footprint at unit distance is finite: this ends
        upper *= 2
    return float(brentq(excess, 0.0, upper, xtol=1e-12, rtol=1e-10))


def min_distance(camera: Camera, shift: float, direction: Direction, tilt_rad: float = 0.0,
                 required: float = config.REQUIRED_OVERLAP, measure: Measure = "ground") -> float:
    """Smallest distance from the bottom at which views ``shift`` apart keep ``required`` overlap."""
    shift = require_non_negative("shift between views", shift)
    return shift / critical_ratio(camera, direction, tilt_rad, required, measure)


def depth_uncertainty(distance, baseline: float, camera: Camera):
    """Eq. (7): R = r Z^2 / (f b - r Z), the depth error of a one-pixel disparity error at Z.

    Accepts an array of distances. Where the disparity b f / Z is one pixel or less the error is
    unbounded and ``inf`` is returned.
    """
    baseline = require_positive("baseline", baseline)
    z = np.asarray(distance, dtype=float)
    if np.any(~np.isfinite(z)) or np.any(z <= 0):
        raise RovlibError("distance must be positive and finite")
    r, f = camera.pixel_size_m, camera.focal_length_m
    denominator = f * baseline - r * z
    with np.errstate(divide="ignore"):
        result = np.where(denominator > 0, r * z**2 / np.where(denominator > 0, denominator, 1.0),
                          np.inf)
    return float(result) if result.ndim == 0 else result


@dataclass(frozen=True)
class RigOption:
    """One row of the rig-design table: what a tilt allows over a distance range."""

    tilt_deg: float
    max_baseline_m: float          # stereo overlap >= required down to the smallest distance
    min_rate_hz: float             # frame overlap >= required at the top speed, smallest distance
    frame_overlap_at_rate: float   # worst frame overlap over the range at the requested rate
    depth_error_m: float           # eq. (7) at the largest distance with the largest baseline


def design_rig(camera: Camera, distance_range: tuple[float, float], speed: float, rate_hz: float,
               tilts_deg=(0, 10, 20, 30, 40, 50, 60),
               required: float = config.REQUIRED_OVERLAP,
               measure: Measure = "ground") -> list[RigOption]:
    """Baselines, tilts and frame rates that keep ``required`` overlap in both senses.

    For each tilt that does not bring the horizon into view: the largest baseline, the lowest frame
    rate for ``speed``, and the frame overlap at ``rate_hz``. Overlap rises with distance, so the
    smallest distance of the range is the binding one; the largest sets the depth error.
    """
    near, far = (require_positive("smallest distance", distance_range[0]),
                 require_positive("largest distance", distance_range[1]))
    if near > far:
        raise RovlibError(f"distance range {near}:{far} is reversed; give it as smallest:largest")
    speed = require_positive("speed", speed)
    rate_hz = require_positive("frame rate", rate_hz)
    options = []
    for tilt_deg in tilts_deg:
        tilt = math.radians(tilt_deg)
        if not sees_only_bottom(camera, tilt):
            continue
        baseline = critical_ratio(camera, "across", tilt, required, measure) * near
        shift_per_frame = critical_ratio(camera, "along", tilt, required, measure) * near
        options.append(RigOption(
            tilt_deg=float(tilt_deg),
            max_baseline_m=baseline,
            min_rate_hz=speed / shift_per_frame,
            frame_overlap_at_rate=frame_overlap(camera, near, speed, rate_hz, tilt, measure),
            depth_error_m=depth_uncertainty(far, baseline, camera),
        ))
    if not options:
        raise RovlibError("every tilt brings the horizon into view; use smaller tilts")
    return options


def sees_only_bottom(camera: Camera, tilt_rad: float) -> bool:
    """True if every ray through the image meets the bottom (the horizon is out of view)."""
    return bool(np.all(_corner_rays_unchecked(camera, tilt_rad)[:, 2] > 1e-9))


def _overlap_at_unit_distance(camera: Camera, ratio: float, direction: Direction,
                              tilt_rad: float, measure: Measure) -> float:
    if direction not in ("across", "along"):
        raise RovlibError(f"direction must be 'across' or 'along', got {direction!r}")
    if measure not in ("image", "ground"):
        raise RovlibError(f"measure must be 'image' or 'ground', got {measure!r}")
    if ratio == 0:  # a footprint and itself: cv2's intersection of coincident edges is unsure
        return 1.0
    first = footprint(camera, 1.0, tilt_rad)
    offset = np.array([0.0, ratio]) if direction == "across" else np.array([ratio, 0.0])
    # in units of the footprint's size: cv2 intersects in float32, and a long lens's footprint
    # (millimetres at unit distance) and its shift lose the digits that tell them apart
    scale = float(np.ptp(first, axis=0).max())
    area, shared = cv2.intersectConvexConvex((first / scale).astype(np.float32),
                                             ((first + offset) / scale).astype(np.float32))
    if area <= 0 or shared is None:
        return 0.0
    area *= scale ** 2
    shared = shared.reshape(-1, 2).astype(float) * scale
    if measure == "ground":
        return float(area / _polygon_area(first))
    pixels = _project_to_image(camera, tilt_rad, shared, distance=1.0)
    return float(min(1.0, _polygon_area(pixels) / (camera.width_px * camera.height_px)))


def _corner_rays_unchecked(camera: Camera, tilt_rad: float) -> np.ndarray:
    corners = np.array([[0, 0, 1], [camera.width_px, 0, 1],
                        [camera.width_px, camera.height_px, 1], [0, camera.height_px, 1]], float)
    directions = np.linalg.solve(camera.intrinsics, corners.T)
    return (mount_rotation(tilt_rad) @ directions).T


def _corner_rays(camera: Camera, tilt_rad: float) -> np.ndarray:
    if not math.isfinite(tilt_rad):
        raise RovlibError(f"tilt must be finite, got {tilt_rad!r}")
    if not sees_only_bottom(camera, tilt_rad):
        half_vfov = math.degrees(camera.field_of_view_rad[1]) / 2
        raise RovlibError(f"tilt {math.degrees(tilt_rad):.1f} deg brings the horizon into view "
                          f"(it must stay below {90 - half_vfov:.1f} deg for this camera)")
    return _corner_rays_unchecked(camera, tilt_rad)


def _project_to_image(camera: Camera, tilt_rad: float, bottom_xy: np.ndarray,
                      distance: float) -> np.ndarray:
    points = np.column_stack([bottom_xy, np.full(len(bottom_xy), distance)])
    in_camera = points @ mount_rotation(tilt_rad)  # R^T p for each row p
    projected = in_camera @ camera.intrinsics.T
    return projected[:, :2] / projected[:, 2:3]


def _polygon_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


@dataclass(frozen=True)
class PaperConclusions:
    """The four statements of §2.3.5 that constrain the camera, evaluated for one camera."""

    max_baseline_at_2m: float     # Fig. 5: "all the considered baselines meet the requirements at 2 m"
    max_speed_at_3m: float        # Fig. 6: "3 m ... to meet the required 75 % ... for all speeds" (5 fps)
    min_distance_untilted: float  # Fig. 8 at alpha = 0: b = 300 mm, v = 0.5 m/s, 5 fps ("0.6 m")
    tilt_for_20cm_deg: float      # Fig. 8: the tilt at which the same requirement is met at 0.2 m
    stereo_min_distance_fig8: float  # Fig. 8's 300 mm baseline, untilted: where stereo overlap holds


def paper_conclusions(camera: Camera, measure: Measure = "ground") -> PaperConclusions:
    """Evaluate §2.3.5's stated conclusions for ``camera`` (notebook 03_rig_geometry compares them)."""
    shift = config.FIG8_SPEED_M_S / config.FRAME_RATE_HZ
    along = critical_ratio(camera, "along", 0.0, measure=measure)
    horizon = math.pi / 2 - camera.field_of_view_rad[1] / 2

    def excess(tilt: float) -> float:
        return min_distance(camera, shift, "along", tilt, measure=measure) - 0.2

    top = horizon - 1e-6
    tilt = brentq(excess, 0.0, top, xtol=1e-10) if excess(0.0) > 0 > excess(top) else math.nan
    return PaperConclusions(
        max_baseline_at_2m=critical_ratio(camera, "across", 0.0, measure=measure) * 2.0,
        max_speed_at_3m=along * 3.0 * config.FRAME_RATE_HZ,
        min_distance_untilted=shift / along,
        tilt_for_20cm_deg=math.degrees(tilt),
        stereo_min_distance_fig8=min_distance(camera, config.FIG8_BASELINE_M, "across", 0.0,
                                              measure=measure),
    )
