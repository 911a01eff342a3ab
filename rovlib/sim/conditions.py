"""Named conditions of the simulated operating envelope: what each changes in the world, the
water, the rig's calibration and its timing.

The paper flies at 0.2-0.6 m over a pool floor with a synchronised, calibrated rig (§3). A
condition moves one thing away from that: the bottom (``relief``, ``sand``, ``tiles``), the water
and light (``turbid``, ``lamps``), the shutter (``blur-5ms`` ...), the calibration the method is
given (``chessboard-calibration``, ``wrong-focal`` ...) or the trigger (``skew-5ms`` ...).
``pool`` changes nothing: it is the default, and every render, recording and flight without a
condition is the one of ``pool``, bit for bit.

Use a name (or several joined by ``+``, applied left to right, e.g. ``relief+turbid+blur-10ms``):

* recordings: ``rovlib simulate --scenario NAME --condition relief`` (or
  ``recording.simulate(..., rig=Rig(condition="relief"))``);
* closed loop: ``rovlib.live.loop.run(scenario, settings=LoopSettings(rig=Rig(condition="relief")))``,
  or ``rovlib live --condition relief``;
* a camera of your own: ``rovlib.sim.recording.build_camera(Rig(condition=...), seed)``.

Conditions are orthogonal to the flight: the distance x speed grid and the fast yaw of the
envelope are scenarios (``rovlib.control.missions.envelope``), so any condition can be flown in any
cell. Whatever the condition, ``truth.csv`` and the loop's truth are those of the left camera at
the frame's instant (the middle of the exposure; the right camera may fire late, the left never
does), and the images are rendered with the true rig; only ``calib.yaml`` / the loop's
calibration carry a calibration condition.

| name | models |
|---|---|
| pool | the paper's trials: flat EUVP-textured floor 2 m deep, ``POOL`` optics, exact calibration |
| relief | rocks and boxes 3-8 cm high every ~0.45 m and a 2 cm undulation: depth discontinuities, occlusions |
| turbid | the ``TURBID`` water: c = 1.6 /m, strong veil, little daylight, forward scatter |
| lamps | a night dive: no daylight, two narrow lamps (hot spots) that move with the vehicle, cos^4 vignetting |
| blur-5ms, blur-10ms, blur-20ms | the shutter open 5/10/20 ms: motion blur along the true image motion |
| chessboard-calibration | the method gets ``rovlib calibrate``'s result on 16 rendered underwater chessboard pairs |
| wrong-focal | the file's focal lengths 0.5 % long (both cameras) |
| wrong-baseline | the file's baseline 0.5 % long |
| wrong-rotation | the file's left-right rotation off by 0.1° about the cameras' y axis (a disparity bias) |
| skew-5ms, skew-10ms, skew-20ms | the right camera fires 5/10/20 ms after the left (no hardware trigger) |
| sand | fine sand: a low-contrast, nearly featureless bottom (``scene.sand_texture``) |
| tiles | a tiled pool floor: 12.5 cm tiles and grout lines, a repeating pattern (``scene.tiled_texture``) |

References: J. S. Jaffe, "Computer modeling and the design of optimal underwater imaging systems",
IEEE J. Oceanic Eng. 15(2), 1990, and B. L. McGlamery, Proc. SPIE 208, 1980 (the image formation
``turbid`` and ``lamps`` change the parameters of, ``rovlib.sim.camera``); S. F. Ray, *Applied
Photographic Optics*, 3rd ed., Focal Press 2002 (natural cos^4 vignetting); Z. Zhang, "A flexible
new technique for camera calibration", IEEE TPAMI 22(11), 2000 (``chessboard-calibration``).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rovlib.calibration.rectification import StereoCalibration, calibrate_files, require_pinhole
from rovlib.core.errors import RovlibError
from rovlib.core.kinematics import skew
from rovlib.sim import chessboard
from rovlib.sim.optics import TURBID, Lamp, Optics
from rovlib.sim.scene import obstacle_field, sand_texture, tiled_texture

#: the night-dive lamps: 12 cm forward of the body origin, 10 cm to each side, aimed 10° inward,
#: narrow beams (cos^12: half power 19° off the axis), so close to the bottom each leaves a hot spot
NIGHT_LAMPS = (Lamp((0.12, -0.10, 0.0), (0.0, math.sin(math.radians(10)),
                                          math.cos(math.radians(10))), power=0.12,
                    beam_exponent=12.0),
               Lamp((0.12, 0.10, 0.0), (0.0, -math.sin(math.radians(10)),
                                         math.cos(math.radians(10))), power=0.12,
                    beam_exponent=12.0))
CALIBRATION_PAIRS = 16      # chessboard pairs for ``chessboard-calibration``
CALIBRATION_PATTERN = (9, 6)
CALIBRATION_SQUARE_M = 0.03
CALIBRATION_SUPERSAMPLE = 1  # one sample per pixel (then the water's blur): 9x faster than 3x3
WRONG_SCALE = 1.005         # wrong-focal, wrong-baseline: 0.5 % long
WRONG_ROTATION_DEG = 0.1    # wrong-rotation, about the left camera's y axis


@dataclass(frozen=True)
class Condition:
    """What a condition changes; every part optional (None or 0: unchanged).

    ``floor(seed)`` gives keyword arguments of ``rovlib.sim.scene.Seabed`` that replace the pool
    floor's (its texture, relief, obstacles); ``optics(optics)`` the optics to render with, from
    the rig's water preset; ``calibration(true, seed)`` the calibration the method is given, from
    the true one; ``exposure_s`` the shutter time (motion blur) and ``trigger_skew_s`` the right
    camera's delay (``rovlib.sim.camera.StereoCamera``).
    """

    name: str
    summary: str
    floor: Callable[[int], dict] | None = None
    optics: Callable[[Optics], Optics] | None = None
    calibration: Callable[[StereoCalibration, int], StereoCalibration] | None = None
    exposure_s: float = 0.0
    trigger_skew_s: float = 0.0

    def __add__(self, other: Condition) -> Condition:
        """Both conditions, ``self``'s first (the floor's keywords must not overlap)."""
        return compose(self, other)


def compose(first: Condition, second: Condition) -> Condition:
    """``first`` then ``second``: floors merged, optics and calibration transforms chained; an
    exposure or skew may be set by one of them only."""
    for field in ("exposure_s", "trigger_skew_s"):
        if getattr(first, field) and getattr(second, field):
            raise RovlibError(f"conditions {first.name} and {second.name} both set {field}")
    floor = _chain_floor(first.floor, second.floor, first.name, second.name)
    optics = _chain(first.optics, second.optics, lambda f, g: lambda o: g(f(o)))
    calibration = _chain(first.calibration, second.calibration,
                         lambda f, g: lambda c, seed: g(f(c, seed), seed))
    return Condition(f"{first.name}+{second.name}", f"{first.summary}; {second.summary}", floor,
                     optics, calibration, first.exposure_s or second.exposure_s,
                     first.trigger_skew_s or second.trigger_skew_s)


def _chain(f, g, join):
    if f is None or g is None:
        return f or g
    return join(f, g)


def _chain_floor(f, g, f_name, g_name):
    if f is None or g is None:
        return f or g

    def floor(seed: int) -> dict:
        a, b = f(seed), g(seed)
        shared = sorted(set(a) & set(b))
        if shared:
            raise RovlibError(f"conditions {f_name} and {g_name} both change the floor's "
                              f"{', '.join(shared)}")
        return {**a, **b}
    return floor


# --- the parts -------------------------------------------------------------------------------

def _relief(seed: int) -> dict:
    return {"relief_amplitude": 0.02, "relief_wavelength": 0.8, "obstacles": obstacle_field(seed),
            "seed": seed}


def _turbid(optics: Optics) -> Optics:
    return TURBID


def _lamps(optics: Optics) -> Optics:
    return dataclasses.replace(optics, ambient=0.0, lamps=NIGHT_LAMPS, vignetting=4.0,
                               name=f"{optics.name}, lamps")


def scaled_focal(calibration: StereoCalibration, scale: float = WRONG_SCALE) -> StereoCalibration:
    """The calibration with both cameras' focal lengths (fx, fy) times ``scale``, rectified anew."""
    K1, K2 = np.array(calibration.K1, float), np.array(calibration.K2, float)
    for K in (K1, K2):
        K[0, 0] *= scale
        K[1, 1] *= scale
    return rectified(calibration, K1=K1, K2=K2)


def scaled_baseline(calibration: StereoCalibration,
                    scale: float = WRONG_SCALE) -> StereoCalibration:
    """The calibration with T (hence the baseline) times ``scale``, rectified anew."""
    return rectified(calibration, T=np.asarray(calibration.T, float) * scale)


def rotated(calibration: StereoCalibration, degrees: float = WRONG_ROTATION_DEG,
            axis=(0.0, 1.0, 0.0)) -> StereoCalibration:
    """The calibration with R followed by a rotation of ``degrees`` about ``axis`` (right camera
    axes; y: the image columns' direction, which shifts the disparity by about f tan(angle)),
    T unchanged, rectified anew."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    extra = cv2.Rodrigues(axis * math.radians(degrees))[0]
    return rectified(calibration, R=extra @ np.asarray(calibration.R, float))


def rectified(calibration: StereoCalibration, **changes) -> StereoCalibration:
    """``calibration`` with some of K1, D1, K2, D2, R, T replaced and E, F, R1, R2, P1, P2, Q
    recomputed as ``rovlib.calibration.rectification`` does (Bouguet, zero disparity at infinity, alpha 0)."""
    require_pinhole(calibration, "the simulated calibration conditions")
    c = {name: np.asarray(getattr(calibration, name), float)
         for name in ("K1", "D1", "K2", "D2", "R", "T")}
    c.update({k: np.asarray(v, float) for k, v in changes.items()})
    size = tuple(int(v) for v in calibration.image_size)
    T = c["T"].reshape(3, 1)
    E = skew(T.ravel()) @ c["R"]  # as simulated_calibration builds them
    F = np.linalg.inv(c["K2"]).T @ E @ np.linalg.inv(c["K1"])
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(c["K1"], c["D1"], c["K2"], c["D2"], size, c["R"],
                                                T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    return StereoCalibration(size, c["K1"], c["D1"], c["K2"], c["D2"], c["R"], T, E, F / F[2, 2],
                             R1, R2, P1, P2, Q, float(calibration.rms))


_calibration_cache: dict = {}


def chessboard_calibration(calibration: StereoCalibration, seed: int = 0,
                           pairs: int = CALIBRATION_PAIRS,
                           supersample: int = CALIBRATION_SUPERSAMPLE) -> StereoCalibration:
    """What ``rovlib calibrate`` makes of ``pairs`` chessboard pairs rendered through the true rig.

    The boards (9 x 6 inner corners, 30 mm squares, 0.55-0.9 m away, tilted up to 35°) are
    rendered by ``rovlib.sim.chessboard`` with its underwater look (contrast 0.45, veil, blur
    1.2 px, noise; ``supersample`` samples per pixel side), written as PNG files and calibrated by ``calibrate_files`` (the command's
    code: corners, Zhang's method per camera, then the pair, outlier pairs rejected). Cached per
    process for a rig, seed and number of pairs (it takes a few seconds).

    With one sample per pixel the board's edges are aliased before the blur, so the corners are
    less exact than the 3 x 3 supersampled boards of rovlib's calibration tests: on the default
    rig, seed 0, the result is 0.3-0.4 % short in focal length, 0.15 % in baseline and 0.3° off in
    R (rms 0.23 px), where 3 x 3 supersampling gives 0.05-0.08 %, 0.03 % and 0.06° (at six
    times the cost). That is the size of error a careful real calibration leaves, but its cause
    here is the renderer's, not the water's.
    """
    require_pinhole(calibration, "the chessboard renderer")
    key = (tuple(np.asarray(getattr(calibration, n), float).tobytes()
                 for n in ("K1", "D1", "K2", "D2", "R", "T")), int(seed), int(pairs),
           int(supersample))
    if key not in _calibration_cache:
        rig = chessboard.StereoRig(tuple(int(v) for v in calibration.image_size),
                                   np.asarray(calibration.K1, float),
                                   np.asarray(calibration.D1, float),
                                   np.asarray(calibration.K2, float),
                                   np.asarray(calibration.D2, float),
                                   np.asarray(calibration.R, float),
                                   np.asarray(calibration.T, float).reshape(3, 1))
        rng = np.random.default_rng(seed)
        poses = chessboard.board_poses(int(pairs), rng, CALIBRATION_PATTERN,
                                       CALIBRATION_SQUARE_M)
        with tempfile.TemporaryDirectory(prefix="rovlib-chessboards-") as folder:
            for k, pose in enumerate(poses):
                left, right = chessboard.render_pair(rig, pose, CALIBRATION_PATTERN,
                                                     CALIBRATION_SQUARE_M, rng=rng,
                                                     supersample=supersample)
                for side, image in (("left", left), ("right", right)):
                    if not cv2.imwrite(str(Path(folder) / f"{side}{k:02d}.png"), image):
                        raise RovlibError(f"could not write a chessboard image in {folder}")
            report = calibrate_files(str(Path(folder) / "left*.png"),
                                     str(Path(folder) / "right*.png"), CALIBRATION_PATTERN,
                                     CALIBRATION_SQUARE_M)
        _calibration_cache.clear()
        _calibration_cache[key] = report.calibration
    return _calibration_cache[key]


# --- the registry ----------------------------------------------------------------------------

def _blur(ms: int) -> Condition:
    return Condition(f"blur-{ms}ms", f"shutter open {ms} ms (motion blur along the image motion)",
                     exposure_s=ms * 1e-3)


def _skew(ms: int) -> Condition:
    return Condition(f"skew-{ms}ms", f"right camera fires {ms} ms after the left",
                     trigger_skew_s=ms * 1e-3)


CONDITIONS: dict[str, Condition] = {c.name: c for c in (
    Condition("pool", "the paper's pool: flat textured floor, pool water, exact calibration"),
    Condition("relief", "rocks and boxes 3-8 cm high on a 2 cm undulation (discontinuities, "
                        "occlusions)", floor=_relief),
    Condition("turbid", "turbid coastal water (c = 1.6 /m, strong veil, forward scatter)",
              optics=_turbid),
    Condition("lamps", "night dive: no daylight, two narrow lamps on the vehicle (hot spots), "
                       "cos^4 vignetting", optics=_lamps),
    *(_blur(ms) for ms in (5, 10, 20)),
    Condition("chessboard-calibration", "the method's calibration from rovlib calibrate on "
                                        f"{CALIBRATION_PAIRS} rendered underwater chessboards",
              calibration=chessboard_calibration),
    Condition("wrong-focal", "the method's calibration has focal lengths 0.5 % long",
              calibration=lambda c, seed: scaled_focal(c)),
    Condition("wrong-baseline", "the method's calibration has the baseline 0.5 % long",
              calibration=lambda c, seed: scaled_baseline(c)),
    Condition("wrong-rotation", "the method's calibration has R off by 0.1 deg about y",
              calibration=lambda c, seed: rotated(c)),
    *(_skew(ms) for ms in (5, 10, 20)),
    Condition("sand", "fine sand: low texture", floor=lambda seed: {"texture": sand_texture(seed)}),
    Condition("tiles", "tiled pool floor: 12.5 cm tiles, grout lines (a repeating pattern)",
              floor=lambda seed: {"texture": tiled_texture(seed)}),
)}
NAMES = tuple(CONDITIONS)


def condition(spec) -> Condition:
    """The condition ``spec`` names (``"relief"``, ``"relief+blur-10ms"``), or ``spec`` itself
    if it is a ``Condition``; a RovlibError listing the known names otherwise."""
    if isinstance(spec, Condition):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise RovlibError(f"a condition is a name or a Condition, got {spec!r}; known: "
                          f"{', '.join(NAMES)}")
    parts = [part.strip() for part in spec.split("+")]
    unknown = [part for part in parts if part not in CONDITIONS]
    if unknown:
        raise RovlibError(f"unknown condition {unknown[0]!r}; known: {', '.join(NAMES)} "
                          f"(join several with +)")
    result = CONDITIONS[parts[0]]
    for part in parts[1:]:
        result = compose(result, CONDITIONS[part])
    return result


def describe() -> list[str]:
    """One line per condition: name and what it models."""
    return [f"{c.name:24s} {c.summary}" for c in CONDITIONS.values()]


__all__ = ["CONDITIONS", "NAMES", "Condition", "chessboard_calibration", "compose", "condition",
           "describe", "rectified", "rotated", "scaled_baseline", "scaled_focal"]
