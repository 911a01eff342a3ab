"""The loop's side of the monocular SLAM peers (``rovlib.methods.orbslam3_mono``): frames between loops
and the initialisation phase, checked with a stand-in method against the simulated vehicle's own
clock and inertial unit (no rendering, no peer process)."""

import numpy as np
import pytest

from rovlib.live import loop, loop_settings, piloting
from rovlib.core.errors import RovlibError
from rovlib.core.measurements import InertialSample
from rovlib.methods.orbslam3 import frames_per_loop
from rovlib.vision.pipeline import Estimate
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.simulated_vehicle import SimulatedVehicle
from rovlib.live.sources import StereoFrame


class ClockSource:
    """Frames stamped with the vehicle's clock, blank images: what SimulatedSource delivers,
    without rendering."""

    finished = False
    status = "ok"

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.index = 0

    def read(self):
        self.index += 1
        t = self.vehicle.t
        image = np.zeros((4, 4), np.uint8)
        return StereoFrame(self.index, t, image, image, t, t)


class StandIn:
    """A method that sees four frames per loop and is valid once the vehicle has moved 5 cm:
    it records what the loop gives it and when."""

    frames_per_loop = 4
    needs_initialisation = True
    timestamps = True

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.dt = 0.2
        self.between, self.loop_frames, self.samples = [], [], []
        self.start_x = vehicle.pose()[0]

    def observe(self, sample):
        if isinstance(sample, InertialSample):
            self.samples.append(sample.time)

    def track_between(self, left, right, t):
        self.between.append((t, len(self.samples)))

    def process(self, left, right, t):
        self.loop_frames.append((t, len(self.samples)))
        moved = self.vehicle.pose()[0] - self.start_x > 0.05
        # the camera's twist (camera y is the vehicle's forward axis), as a method measures it
        surge = self.vehicle.vehicle.nu[0]
        return Estimate(np.array([0.0, surge, 0.0, 0.0, 0.0, 0.0]) if moved else np.zeros(6),
                        moved, "ok" if moved else "not initialised", 0, 0, 0, 0,
                        0.4 if moved else 0.0, 0.4 if moved else 0.0, moved, {})


def fly_stand_in(monkeypatch, duration=2.0):
    settings = loop_settings.LoopSettings(method="orbslam3-mono-imu", vocabulary="unused")
    camera = recording.build_camera()
    scenario = missions.scenario("constant-surge", 0.1)
    vehicle = SimulatedVehicle(settings, camera, recording.start_pose(camera, scenario))
    method = StandIn(vehicle)
    monkeypatch.setattr(piloting, "vision_method", lambda *args, **kwargs: method)
    log = loop.fly(ClockSource(vehicle), vehicle, scenario.setpoints, duration, settings,
                   camera.calibration)
    return log, method, vehicle


@pytest.mark.slow
def test_the_frames_between_loops_come_at_the_cameras_rate_with_every_inertial_sample(
        monkeypatch):
    log, method, vehicle = fly_stand_in(monkeypatch)
    frames = sorted(method.between + method.loop_frames)
    times = np.array([t for t, _ in frames])
    # one frame every 50 ms of the vehicle's clock, none twice, none missing
    assert np.allclose(np.diff(times), 0.05, atol=1e-9), np.diff(times)
    assert len(method.between) == 3 * len(method.loop_frames)  # three after each loop frame
    # every 100 Hz sample of the vehicle's unit, in time order, each once
    samples = np.array(method.samples)
    assert np.all(np.diff(samples) > 0) and np.allclose(np.diff(samples), 0.01, atol=1e-6)
    # each frame has been given every sample up to its time before it is tracked
    for t, count in frames:
        assert np.all(samples[:count] <= t + 1e-9)
        assert count == len(samples) or samples[count] > t - 1e-9
    # the loop frames are the vehicle's loop instants, after the initialisation phase
    start = log.summary["initialisation_s"]
    loop_times = np.array([t for t, _ in method.loop_frames])
    assert np.allclose(loop_times[-len(log):], start + log["t"], atol=1e-9)


@pytest.mark.slow
def test_the_initialisation_phase_moves_the_vehicle_until_the_method_is_valid(monkeypatch):
    log, method, vehicle = fly_stand_in(monkeypatch)
    summary = log.summary
    assert summary["initialised"] is True and summary["initialisation_rest"] is True
    # valid once the vehicle had moved 5 cm, and for settle_s (1 s) more; then brought to rest
    assert 1.0 < summary["initialisation_s"] < loop.INITIALISATION.max_s
    moved = vehicle.pose()[0] - method.start_x
    assert moved > 0.05
    # the run starts from rest, as the other methods' runs do (the true surge, not the method's)
    assert log["t"][0] == 0.0 and abs(log["surge_m_s"][0]) < 0.01
    assert log["vision_valid"].all()


def test_a_camera_rate_that_is_no_multiple_of_the_loops_is_refused():
    assert frames_per_loop(5.0, 20.0) == 4 and frames_per_loop(5.0, 5.0) == 1
    for rate in (12.0, 2.5):
        with pytest.raises(RovlibError, match="whole multiple"):
            frames_per_loop(5.0, rate)
