"""How the closed loop runs (``LoopSettings``), the vision methods it can fly, and the controllers a
setting gives (``controllers``; paper §2.5, Table 1).

Everything the loop is told before it starts: period, vision method and pipeline configuration,
the controllers and their preset, the safety rules' timeouts, the simulated vehicle and rig for
``rovlib.live.loop.run``. Checked as a whole (``LoopSettings.check``), so that a bad setting
fails before anything is flown.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rovlib.control import fuzzy, preset as rovlib_control
from rovlib.core import config
from rovlib.vision import pipeline
from rovlib.control.allocation import LAYOUTS
from rovlib.core.errors import RovlibError, require_non_negative, require_positive
from rovlib.estimation.imu_noise import DATASHEET, ImuNoise

# Nothing of the simulator is imported here: ``rig``'s type is for readers and type checkers only
if TYPE_CHECKING:
    from rovlib.sim import recording

VISION_METHODS = ("stereo", "laser", "stereo-vo", "imu")  # the paper's four, in its order
# methods run by an external peer process: the real ORB-SLAM3 stereo, the paper's
# "SLAM stereo" itself (``rovlib.methods.orbslam3``; needs ``make peers``), beside the analogue stereo-vo
PEER_METHODS = ("orbslam3-stereo", "orbslam3-mono-laser", "orbslam3-mono-imu")
# methods whose vehicle carries the two laser pointers, and those fed the accelerometer and gyro
LASER_METHODS = ("laser", "orbslam3-mono-laser")
INERTIAL_METHODS = ("imu", "orbslam3-mono-imu")
SAFE_MODES = ("hold-depth", "stop")
FUZZY_ENGINES = ("lookup", "skfuzzy")


@dataclass(frozen=True)
class LoopSettings:
    """How the loop runs. ``measurement="truth"`` feeds the controllers the true values (no
    rendering: fast, for tuning); ``fuzzy="skfuzzy"`` evaluates scikit-fuzzy live each loop
    (the paper's way) instead of the lookup surface."""

    period_s: float = config.LOOP_PERIOD_S
    measurement: str = "stereo"  # or "truth"
    method: str = "stereo"  # a VISION_METHODS or PEER_METHODS name
    vehicle: str = "videoray"  # its thruster layout, a rovlib.control.allocation.LAYOUTS name
    # the simulated rig (``rovlib.sim.recording.Rig``: baseline, tilt, water, condition) that
    # ``run`` flies; None: its default. Only the simulator reads it: a real run's camera sits
    # where its mount says (``fly(mount=)``, else the source's camera's)
    rig: recording.Rig | None = None
    pipeline: pipeline.PipelineConfig = pipeline.FAST
    factors: dict = field(default_factory=dict)  # controller name -> (ke, kd, ku) overrides
    seed: int = 0
    fuzzy: str = "lookup"
    vision_timeout_s: float = 2.0
    safe_mode: str = "hold-depth"
    max_speed_m_s: float = 1.5  # above the top speed of inspection-class ROVs (Pro III: 1.3 m/s)
    surge_integral: float = 0.0  # k_i (command per m): integral action on surge, beyond the paper
    imu_filter: dict = field(default_factory=dict)  # ScaleFilter overrides for the IMU method
    # the inertial unit's datasheet noise the IMU methods are given (``rovlib.estimation.imu_noise``; the
    # simulator's unit keeps its own, the world's); ``imu_filter`` overrides it for the analogue
    imu_noise: ImuNoise = DATASHEET
    vocabulary: str | None = None  # ORB-SLAM3's DBoW2 file for a peer method (run resolves it)
    # the frames/s a peer method sees (a whole multiple of the loop's rate; None: the loop's for
    # orbslam3-stereo, 20 for the monocular peers, ``rovlib.methods.orbslam3_mono``)
    peer_rate_hz: float | None = None
    # "paper": the paper's three fuzzy PD controllers (Tables 2-5 as published here); "rovlib":
    # gyro-aided heading, fuzzy PD + I with feedforward, no setpoint kicks (rovlib.control.preset)
    controller: str = "paper"
    gains: dict = field(default_factory=dict)  # rovlib preset: rovlib_control.Gains overrides
    # rovlib preset: the plant model it is given (rovlib.control.vehicle_model.VehicleModel, the user's
    # file): its gains and feedforwards come from it; None: default gains, no feedforward.
    # Never the simulator's own parameters: ``vehicle`` names the simulated hull only.
    model: object = None

    def check(self) -> "LoopSettings":
        require_positive("period", self.period_s)
        if self.controller not in rovlib_control.PRESETS:
            raise RovlibError(f"unknown controller preset {self.controller!r}; known: "
                              f"{', '.join(rovlib_control.PRESETS)}")
        if self.controller == "rovlib":
            rovlib_control.gains(self.gains)
        if self.model is not None:
            self.model.check()
        require_non_negative("vision timeout", self.vision_timeout_s)
        require_non_negative("surge integral gain", self.surge_integral)
        for name, value, known in (("measurement", self.measurement, ("stereo", "truth")),
                                   ("method", self.method, VISION_METHODS + PEER_METHODS),
                                   ("vehicle", self.vehicle, tuple(LAYOUTS)),
                                   ("fuzzy engine", self.fuzzy, FUZZY_ENGINES),
                                   ("safe mode", self.safe_mode, SAFE_MODES)):
            if value not in known:
                raise RovlibError(f"unknown {name} {value!r}; known: {', '.join(known)}")
        if not isinstance(self.imu_noise, ImuNoise):
            raise RovlibError("imu_noise must be a rovlib.estimation.imu_noise.ImuNoise (imu_noise.load "
                              f"reads a Kalibr imu.yaml), got {type(self.imu_noise).__name__}")
        return self


def controllers(settings: LoopSettings) -> dict[str, fuzzy.FuzzyPD]:
    """The three fuzzy PD controllers (+ the safe state's depth hold) with the paper's factors,
    or the settings' overrides; evaluated by the lookup surface or scikit-fuzzy live."""
    evaluate = None
    if settings.fuzzy == "skfuzzy":
        simulation = fuzzy.reference_controller()

        def evaluate(e, de):
            return fuzzy.reference_output(e, de, simulation)
    made = {}
    for name, preset in (("heading", fuzzy.HEADING), ("surge", fuzzy.SURGE),
                         ("distance", fuzzy.DISTANCE), ("depth", fuzzy.DISTANCE)):
        overrides = {"evaluate": evaluate}
        factors = settings.factors.get(name)
        if factors is not None:
            overrides["scaling"] = tuple(factors)
        if name == "depth":
            overrides.update(setpoint_range=None, name="depth hold")
        made[name] = preset.controller(settings.period_s, **overrides)
    return made
