"""The water and the light of a simulated dive: lamps and the optics of image formation.

``Optics`` holds the parameters of the image formation model in ``rovlib.sim.camera``'s docstring
(after Jaffe 1990 / McGlamery 1980 as simplified by Akkaynak & Treibitz 2018): beam attenuation,
veiling light, ambient irradiance, lamps (``Lamp``), vignetting, blur, forward scatter, noise and
gain; ``CLEAR_WATER``, ``POOL`` (the paper's trials) and ``TURBID`` are the presets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rovlib.core.errors import (RovlibError, as_finite, finite_vector, require_non_negative,
                           require_positive)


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
