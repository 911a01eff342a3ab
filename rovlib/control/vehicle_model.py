"""A vehicle's plant model: what ``rovlib identify`` fits and ``rovlib live --model`` flies with.

Each controlled axis — surge, yaw, heave — is one nonlinear first-order equation in its body
velocity x (surge u in m/s, yaw rate r in rad/s, heave w in m/s, + down as Fossen's z):

    inertia · ẋ = thrust(c) − linear · x − quadratic · x|x| + bias

with c the loop's normalised demand for that axis in [−1, 1] (``rovlib.control.mixing.normalised_mix``,
whose inversion of the thrust law makes the axis force proportional to c), thrust(c) = c · forward
for c ≥ 0 and c · reverse for c < 0 (the force or moment at full demand each way: the thrusters'
datasheet through their layout, ``rovlib.control.mixing.capacity``); inertia the rigid-body term plus the
added mass (m − X_u̇, I_z − N_ṙ, m − Z_ẇ; Fossen, *Handbook of Marine Craft Hydrodynamics and
Motion Control*, Wiley 2011, §6.4), linear and quadratic the damping (−X_u, −X_|u|u, …; §6.4.2), and
bias a steady force at zero demand (heave: weight − buoyancy, + sinking; surge or yaw: a tether's
steady pull). Roll, pitch and sway are left to the vehicle's own stability, as the paper's
three-thruster VideoRay leaves them. ``lag`` is the thrusters' first-order time constant (s): the
propellers follow a demand with it (the datasheet's, or identified; 0 when unknown), and it sets
how fast a controller may be (``rovlib.control.preset.derived_gains``).

Where the thrust at full demand is not known (an autopilot that mixes its own thrusters), the file
says ``thrust_known: false``, forward = reverse = 1 and every other term is per unit of demand:
the controller needs no more, since its feedforward and its gains depend only on the ratios
(``rovlib.control.preset.derived_gains``).

The file (YAML), as ``save`` writes it::

    rovlib_vehicle_model: 1
    name: my BlueROV2
    thrust_known: true
    surge: {inertia: 17.0, linear: 4.03, quadratic: 18.18, bias: 0.0, forward: 108.8,
            reverse: 108.8, lag: 0.43, uncertainty: {inertia: 0.4, ...}, residual_rms: 0.004}
    yaw: {...}
    heave: {...}

``uncertainty`` (one standard deviation per fitted term) and ``residual_rms`` (the fit's RMS
output error, in the unit of what was measured: m/s of vision's surge, rad of the compass's
heading, m of the depth; ``rovlib.control.identification``) are what ``rovlib identify`` reports; a
hand-written file may leave them out.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from rovlib.core.errors import (RovlibError, as_finite, read_yaml, require_non_negative,
                           require_positive)

AXES = ("surge", "yaw", "heave")
UNITS = {"surge": "m/s", "yaw": "rad/s", "heave": "m/s"}
FITTED = ("inertia", "linear", "quadratic", "bias")
FORMAT_KEY = "rovlib_vehicle_model"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class AxisModel:
    """One axis of the model (module docstring): inertia · ẋ = thrust(c) − linear · x −
    quadratic · x|x| + bias."""

    inertia: float
    linear: float
    quadratic: float
    bias: float = 0.0
    forward: float = 1.0
    reverse: float = 1.0
    lag: float = 0.0
    uncertainty: dict = field(default_factory=dict)
    residual_rms: float = math.nan

    def check(self, axis: str) -> "AxisModel":
        require_positive(f"{axis} inertia", self.inertia)
        require_non_negative(f"{axis} linear damping", self.linear)
        require_non_negative(f"{axis} quadratic damping", self.quadratic)
        as_finite(f"{axis} bias", self.bias)
        require_positive(f"{axis} forward thrust", self.forward)
        require_positive(f"{axis} reverse thrust", self.reverse)
        if require_non_negative(f"{axis} thruster lag", self.lag) > 5.0:
            raise RovlibError(f"{axis} thruster lag {self.lag:g} s is beyond 5 s: a time "
                              "constant, not a delay in milliseconds?")
        if self.linear == 0 and self.quadratic == 0:
            raise RovlibError(f"{axis} has no damping (linear and quadratic both 0): the axis "
                              "would have no steady speed")
        return self

    def thrust(self, demand: float) -> float:
        """The force (or moment) of a normalised demand."""
        return demand * (self.forward if demand >= 0 else self.reverse)

    def acceleration(self, velocity: float, demand: float) -> float:
        """ẋ at velocity x and demand c."""
        drag = self.linear * velocity + self.quadratic * velocity * abs(velocity)
        return (self.thrust(demand) - drag + self.bias) / self.inertia

    def holding_demand(self, velocity: float) -> float:
        """The demand whose thrust holds ``velocity`` against the damping and the bias (the
        feedforward), clipped to [−1, 1]."""
        force = self.linear * velocity + self.quadratic * velocity * abs(velocity) - self.bias
        demand = force / (self.forward if force >= 0 else self.reverse)
        return max(-1.0, min(1.0, demand))

    def slope(self, velocity: float = 0.0) -> float:
        """∂(drag)/∂x at ``velocity``: the damping the linearised axis feels there."""
        return self.linear + 2.0 * self.quadratic * abs(velocity)

    def scaled(self, factor: float) -> "AxisModel":
        """Every fitted term times ``factor`` (the inertia and damping a model wrong by
        that much; the thrust, which the datasheet gives, is kept)."""
        return replace(self, inertia=self.inertia * factor, linear=self.linear * factor,
                       quadratic=self.quadratic * factor, bias=self.bias * factor,
                       uncertainty={}, residual_rms=math.nan)


@dataclass(frozen=True)
class VehicleModel:
    """The three axes and where they came from."""

    surge: AxisModel
    yaw: AxisModel
    heave: AxisModel
    name: str = "vehicle"
    thrust_known: bool = True
    source: str = ""

    def check(self) -> "VehicleModel":
        for axis in AXES:
            getattr(self, axis).check(axis)
        return self

    def axis(self, name: str) -> AxisModel:
        if name not in AXES:
            raise RovlibError(f"unknown axis {name!r}; known: {', '.join(AXES)}")
        return getattr(self, name)

    def scaled(self, factor: float) -> "VehicleModel":
        """Every axis's fitted terms times ``factor`` (``AxisModel.scaled``)."""
        require_positive("model scale", factor)
        return replace(self, **{a: getattr(self, a).scaled(factor) for a in AXES},
                       source=f"{self.source} x{factor:g}".strip())


def load(path: str | os.PathLike) -> VehicleModel:
    """A model file (module docstring), checked; one line naming the file and the key on any
    fault."""
    path = Path(path)
    data = read_yaml(path, "vehicle model")
    if not isinstance(data, dict) or FORMAT_KEY not in data:
        raise RovlibError(f"vehicle model {path} lacks the key {FORMAT_KEY!r} (write one with "
                          "rovlib identify)")
    if data[FORMAT_KEY] != FORMAT_VERSION:
        raise RovlibError(f"vehicle model {path}: {FORMAT_KEY} is {data[FORMAT_KEY]!r}, this "
                          f"rovlib reads {FORMAT_VERSION}")
    axes = {}
    for axis in AXES:
        entry = data.get(axis)
        if not isinstance(entry, dict):
            raise RovlibError(f"vehicle model {path} lacks the {axis} axis (a mapping with "
                              f"{', '.join(FITTED[:3])})")
        unknown = set(entry) - set(AxisModel.__dataclass_fields__)
        if unknown:
            raise RovlibError(f"vehicle model {path}, {axis}: unknown key "
                              f"{sorted(unknown)[0]!r}")
        for key in ("inertia", "linear", "quadratic"):
            if key not in entry:
                raise RovlibError(f"vehicle model {path}, {axis}: missing {key!r}")
        try:
            values = {k: as_finite(f"{axis} {k}", v) for k, v in entry.items()
                      if k not in ("uncertainty", "residual_rms")}
            uncertainty = entry.get("uncertainty") or {}
            if not isinstance(uncertainty, dict):
                raise RovlibError(f"{axis} uncertainty must be a mapping")
            uncertainty = {str(k): as_finite(f"{axis} uncertainty {k}", v)
                           for k, v in uncertainty.items()}
            residual = entry.get("residual_rms")
            residual = math.nan if residual is None else as_finite(f"{axis} residual_rms",
                                                                   residual)
            axes[axis] = AxisModel(**values, uncertainty=uncertainty,
                                   residual_rms=residual).check(axis)
        except RovlibError as exc:
            raise RovlibError(f"vehicle model {path}: {exc}") from None
    thrust_known = data.get("thrust_known", True)
    if not isinstance(thrust_known, bool):
        raise RovlibError(f"vehicle model {path}: thrust_known must be true or false")
    return VehicleModel(**axes, name=str(data.get("name", path.stem)), thrust_known=thrust_known,
                        source=str(data.get("source", path)))


def save(model: VehicleModel, path: str | os.PathLike) -> Path:
    """Write ``model`` (checked) as YAML through a temporary file: a partial file never
    replaces a good one."""
    import yaml

    from rovlib.core.tables import check_output_path

    model.check()
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise RovlibError(f"vehicle model file {path} must end in .yaml or .yml")
    check_output_path(path, path.suffix.lower(), "vehicle model file")
    data = {FORMAT_KEY: FORMAT_VERSION, "name": model.name, "thrust_known": model.thrust_known,
            "source": model.source}
    for axis in AXES:
        entry = asdict(getattr(model, axis))
        if not math.isfinite(entry["residual_rms"]):
            del entry["residual_rms"]
        if not entry["uncertainty"]:
            del entry["uncertainty"]
        data[axis] = {k: (float(v) if isinstance(v, float) else v) for k, v in entry.items()}
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                         suffix=".partial")
    try:
        with os.fdopen(handle, "w") as file:
            file.write(f"# {UNITS['surge']} surge, {UNITS['yaw']} yaw, {UNITS['heave']} heave "
                       "(+ down); see rovlib.control.vehicle_model\n")
            yaml.safe_dump(data, file, sort_keys=False)
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise
    return path


__all__ = ["AXES", "AxisModel", "VehicleModel", "load", "save"]
