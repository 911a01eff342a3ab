"""rovlib as ArduSub's velocity and distance sensor (``rovlib.live.mavlink_sensor``, ``--sensor-only``)
against the ArduSub-like endpoint on the loopback interface (``rovlib.sim.ardusub``): what the
stub received is the truth for the messages, the rendered flight's ``truth.csv`` for their
values, and the expected fields are written out here by hand from the MAVLink definitions and
ArduPilot's handlers (EKF3's confidence model, the rangefinder's orientation), not taken from
rovlib. Every wait is bounded; every stub and connection ends in the test's teardown."""

import math
import re

import numpy as np
import pytest
from scipy import stats

from rovlib.control import missions
from rovlib.live import loop_settings, piloting, sources
from rovlib.recordings import runlog
from rovlib.vision import pipeline
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.core.kinematics import rotation_matrix
from rovlib.live.mavlink_sensor import MavlinkSensor, confidence, sensor_messages
from rovlib.sim import recording
from rovlib.control.vehicles import DryRunVehicle, Readings
from test_mavlink import FAST_HEARTBEAT, link, wait_for  # noqa: F401 (the fixture)

SENSOR_KINDS = {"HEARTBEAT", "VISION_POSITION_DELTA", "DISTANCE_SENSOR"}
PITCH_270 = 25  # MAV_SENSOR_ROTATION_PITCH_270: downward-facing (common.xml)
UNKNOWN_TYPE = 4  # MAV_DISTANCE_SENSOR_UNKNOWN


@pytest.fixture
def sensor(link):
    """Sensor connections to ``link``'s port, closed before its stubs stop."""
    made = []

    def make(**options):
        options.setdefault("discovery_s", 0.3)
        made.append(MavlinkSensor(f"udpin:127.0.0.1:{link.port}", **options))
        return made[-1]

    yield make
    for connection in made:
        connection.close()


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """2 s of constant surge from rest (0 -> 0.2 m/s at 0.4 m): the first interval has no
    velocity, the vehicle pitches as it accelerates."""
    return recording.simulate(missions.scenario("constant-surge", 0.2),
                              tmp_path_factory.mktemp("sensor") / "rec", 2.2)


def decision(**fields):
    """A Decision with the sensor fields given and everything else a loop would hold."""
    base = dict(commands=np.zeros(4), yaw=0.0, surge=0.0, heave=0.0, surge_raw=math.nan,
                surge_filtered=math.nan, distance_raw=math.nan, distance_filtered=math.nan,
                vision_valid=True, distance_valid=True, safe=False, status="ok", n_features=0,
                n_tracked=0, timings_ms={})
    return piloting.Decision(**{**base, **fields})


def test_the_fields_by_hand():
    # 0.2 m/s forward, 10 mm/s to starboard, 5 mm/s up, turning to starboard at 0.1 rad/s,
    # over 0.2 s from the frame at 3.4 s; velocity sigma 0.3 m/s (worst axis), range 0.4537 m
    # with a standard error of 3 mm
    covariance = np.diag([0.3 ** 2, 0.1 ** 2, 0.05 ** 2, 1e-4, 1e-4, 1e-4])
    d = decision(frame_t=3.4, interval_s=0.2, body_twist=np.array([0.2, 0.01, -0.005, 0, 0, 0.1]),
                 body_covariance=covariance, bottom_range_m=0.4537, bottom_range_std_m=0.003)
    messages = sensor_messages(d)
    delta, distance = messages.delta, messages.distance
    assert delta["time_usec"] == 3_400_000 and delta["time_delta_usec"] == 200_000  # µs
    assert delta["angle_delta"] == pytest.approx([0.0, 0.0, 0.02])  # rad: 0.1 rad/s x 0.2 s
    # the displacement (0.04, 0.002, -0.001) m in the first frame, expressed in the current one:
    # turned back by the 0.02 rad yaw
    c, s = math.cos(0.02), math.sin(0.02)
    assert delta["position_delta"] == pytest.approx([c * 0.04 + s * 0.002, -s * 0.04 + c * 0.002,
                                                     -0.001], abs=1e-12)
    # EKF3: velErr = VERR_MIN + (VERR_MAX - VERR_MIN)(1 - confidence/100), defaults 0.1, 0.9;
    # rovlib's sigma = sqrt(1.5) x 0.3 m/s
    assert delta["confidence"] == pytest.approx(100 * (0.9 - math.sqrt(1.5) * 0.3) / 0.8)
    assert distance["current_distance"] == 45  # cm
    assert (distance["min_distance"], distance["max_distance"]) == (20, 200)  # 0.2-2 m, cm
    assert distance["orientation"] == PITCH_270 and distance["type"] == UNKNOWN_TYPE
    assert distance["time_boot_ms"] == 3400
    assert distance["covariance"] == 1  # 2 x (0.3 cm)² = 0.18 cm², rounded up to the field's step
    assert distance["signal_quality"] == round(100 * (1 - math.sqrt(2) * 0.003 / 0.06))  # 93
    worse = sensor_messages(decision(frame_t=3.4, interval_s=0.2, body_twist=np.zeros(6),
                                     bottom_range_m=0.4537, bottom_range_std_m=0.02)).distance
    assert worse["covariance"] == 8 and worse["signal_quality"] == 53  # 2 x 4 cm², 100(1-0.47)


def test_confidence_inverts_ekf3s_model():
    def ekf_velocity_error(conf, low=0.05, high=0.5):  # NavEKF3_core::writeBodyFrameOdom
        return low + (high - low) * (1 - 0.01 * conf)

    for sigma in (0.06, 0.1, 0.3, 0.49):
        conf = confidence(np.eye(3) * sigma ** 2 / 1.5, 0.05, 0.5)
        assert ekf_velocity_error(conf) == pytest.approx(sigma)
    assert confidence(np.eye(3) * 1e-6) == 100.0  # mm/s: below EK3_VIS_VERR_MIN
    assert confidence(np.eye(3) * 4.0) == 0.0  # 2 m/s: beyond EK3_VIS_VERR_MAX
    assert confidence(np.full((3, 3), math.nan)) == 0.0  # unknown: the EKF's largest error
    tilted = np.array([[0.01, 0.009, 0], [0.009, 0.01, 0], [0, 0, 1e-4]])  # worst along x + y
    assert confidence(tilted, scale=1.0) == pytest.approx(100 * (0.9 - math.sqrt(0.019)) / 0.8)


def test_invalid_intervals_send_nothing_and_no_field_is_ever_nan():
    good = dict(frame_t=1.0, interval_s=0.2, body_twist=np.full(6, 0.01), bottom_range_m=0.5,
                bottom_range_std_m=1e-4)
    assert sensor_messages(decision(**good)).delta is not None
    for change, reason in (({"vision_valid": False}, "velocity invalid"),
                           ({"body_twist": np.full(6, math.nan)}, "no velocity"),
                           ({"interval_s": math.nan}, "no interval"),
                           ({"interval_s": 0.0}, "no interval")):
        messages = sensor_messages(decision(**{**good, **change}))
        assert messages.delta is None and messages.delta_skipped == reason
    for change in ({"distance_valid": False}, {"bottom_range_m": math.nan}):
        assert sensor_messages(decision(**{**good, **change})).distance is None
    rng = np.random.default_rng(3)
    specials = (math.nan, math.inf, -math.inf, 0.0, -1.0, 1e9)
    for _ in range(400):  # anything a loop could hold: whatever is sent is finite
        pick = lambda shape=(): np.where(rng.random(shape) < 0.2,  # noqa: E731
                                         rng.choice(specials, shape), rng.normal(0, 1, shape))
        d = decision(frame_t=float(abs(pick())), interval_s=float(pick()),
                     body_twist=pick((6,)), body_covariance=pick((6, 6)),
                     bottom_range_m=float(pick()), bottom_range_std_m=float(pick()),
                     vision_valid=bool(rng.random() < 0.8), distance_valid=bool(rng.random() < 0.8))
        for fields in filter(None, (sensor_messages(d).delta, sensor_messages(d).distance)):
            assert np.isfinite(np.hstack(list(fields.values())).astype(float)).all()


def test_the_plane_fits_standard_error_is_the_spread_of_its_distance():
    # Monte Carlo truth: a bottom tilted 8 degrees 0.45 m along the axis, fresh depth noise of
    # 0.5 mm per point; the spread of the fitted distance against the standard error reported
    rng = np.random.default_rng(11)
    normal = np.array([math.sin(0.14), 0.0, math.cos(0.14)])
    xy = rng.uniform(-0.2, 0.2, (120, 2))
    z = (0.45 * normal[2] - normal[0] * xy[:, 0]) / normal[2]
    fits = [pipeline.bottom_plane(np.column_stack([xy, z + rng.normal(0, 5e-4, 120)]))
            for _ in range(300)]
    spread = np.std([f.distance for f in fits])
    assert np.median([f.distance_std for f in fits]) == pytest.approx(spread, rel=0.15)
    plane = fits[0]
    along = np.array([0.0, math.sin(0.3), math.cos(0.3)])  # 0.3 rad off the axis
    r, std = plane.range_along(along)
    assert r == pytest.approx(plane.altitude / (plane.normal @ along))
    assert std > 0 and plane.range_along([0, 0, 1])[0] == pytest.approx(plane.distance)
    assert math.isnan(plane.range_along([1.0, 0, 0.05])[0])  # n·u < 0.2: seen edge-on


@pytest.mark.slow
def test_the_body_velocity_and_its_covariance_cover_the_true_error():
    # a rendered survey window with a heading step, the camera tilted 15 degrees forward: the
    # loop's body-axes twist against truth.csv's camera twist turned into body axes by hand
    tilt = math.radians(15)
    camera = recording.build_camera(recording.Rig(tilt_rad=tilt))
    frames = recording.fly_window(missions.scenario("survey", 0.15), 29.6, 18, camera=camera)
    truth = recording.truth_rows(frames)
    settings = loop_settings.LoopSettings(rig=recording.Rig(tilt_rad=tilt))
    pilot = piloting.Pilot(settings, camera.calibration, DryRunVehicle().layout)
    c, s = math.cos(tilt), math.sin(tilt)
    # body axes of the camera's (x right, y down the image, z optical axis) at a forward tilt:
    # camera x = body y; camera z = down tilted forward; camera y = the rest (right-handed)
    R_bc = np.array([[0, -c, s], [1, 0, 0], [0, s, c]])
    assert np.allclose(R_bc, mount_rotation(tilt))
    normalised, covered = [], 0
    for k, frame in enumerate(frames):
        stereo = sources.StereoFrame(k, frame.t, *frame.images, frame.t, frame.t)
        d = pilot.step(frame.t, stereo, Readings(frame.t), frame.setpoints)
        if k == 0 or not d.vision_valid:
            assert np.isnan(d.body_twist).all()  # no velocity: NaN, never zeros
            continue
        assert d.interval_s == pytest.approx(0.2) and d.frame_t == pytest.approx(frame.t)
        twist_c = np.array([truth[k - 1][q] for q in "uvwpqr"])
        error = d.body_twist[:3] - R_bc @ twist_c[:3]
        assert np.abs(error).max() < 0.02
        chi2 = error @ np.linalg.solve(d.body_covariance[:3, :3], error)
        normalised.append(chi2)
        covered += chi2 / 1.5 <= stats.chi2.ppf(0.95, 3)  # with mavlink_sensor.VARIANCE_SCALE
        # the range along body z over the level floor: the renderer's distance along the
        # optical axis times the ratio of the two directions' downward components
        down = rotation_matrix(*frame.eta[3:]) @ np.column_stack([R_bc[:, 2], [0, 0, 1]])
        wanted = frame.distance_m * down[2, 0] / down[2, 1]
        assert d.bottom_range_m == pytest.approx(wanted, rel=0.003)
        assert 0 < d.bottom_range_std_m < 0.003
    assert len(normalised) >= 14
    ratio = np.median(normalised) / stats.chi2.median(3)
    print(f"{len(normalised)} intervals: median chi2 / chi2(3)'s {ratio:.2f}, {covered} within "
          f"the 95 % ellipse of the covariance x 1.5")
    assert 0.3 < ratio < 3.0, ratio  # the least-squares covariance is of the right size
    assert covered >= 0.75 * len(normalised), (covered, len(normalised))


@pytest.mark.slow
def test_a_sensor_only_session_sends_one_delta_and_distance_a_loop_and_never_commands(
        link, sensor, rendered, tmp_path, capsys):
    stub = link.stub(rates_hz={})  # ArduSub's own rates: heartbeat at 1 Hz
    vehicle = f"mavlink:udpin:127.0.0.1:{link.port}"
    source = ["--recording", str(rendered / "left"), str(rendered / "right"), "--calib",
              str(rendered / "calib.yaml")]
    path = tmp_path / "sensor.csv"
    assert main(["live", "--scenario", "constant-surge", "--duration", "2", "--log", str(path),
                 *source, "--vehicle", vehicle, "--sensor-only", "--drop", "0.15",
                 "--seed", "4"]) == 0
    out = capsys.readouterr().out
    record = runlog.read_log(path)
    # every tick of 2 s at 0.2 s flown, or counted as missed on a loaded machine (test_mavlink)
    missed = int(re.search(r"missed ticks (\d+)", out).group(1))
    assert len(record) + missed == 11 and len(record) >= 6, out[-2000:]
    assert {r.type for r in stub.received} <= SENSOR_KINDS  # no MANUAL_CONTROL, no command
    assert not stub.armed and stub.mode == "MANUAL" and stub.events == []
    beats = np.diff(stub.gcs_heartbeats)
    assert len(stub.gcs_heartbeats) >= 2 and beats.max() < 1.15  # its heartbeat went on
    deltas = [r.fields for r in stub.received if r.type == "VISION_POSITION_DELTA"]
    distances = [r.fields for r in stub.received if r.type == "DISTANCE_SENSOR"]
    # one of each per loop whose velocity (distance) was valid, none for the others
    assert len(deltas) == int(record["vision_valid"].sum()) >= 3
    assert len(distances) == int(record["distance_valid"].sum())
    assert not record["vision_valid"].all()  # the first frame, the dropped ones: not sent
    times = np.array([f["time_usec"] for f in deltas])
    assert (np.diff(times) > 0).all() and np.all(times % 200_000 == 0)  # the frames' times, µs
    truth = recording.read_truth(rendered / "truth.csv")
    frame_of = {int(round(t * 5)): i for i, t in enumerate(truth["t"])}
    valid_frames = set()
    for f in deltas:
        end = f["time_usec"] // 200_000
        start = (f["time_usec"] - f["time_delta_usec"]) // 200_000
        assert f["time_delta_usec"] % 200_000 == 0 and end > start  # after a drop: 2 periods
        valid_frames.add(end)
        # the surge over the interval: truth's mean of the camera's -v (untilted) over its frames
        surge = -np.mean([truth["v"][frame_of[k]] for k in range(start, end)])
        measured = f["position_delta"][0] / (f["time_delta_usec"] * 1e-6)  # m over µs
        assert measured == pytest.approx(surge, abs=0.01)
        assert abs(f["angle_delta"][2]) < 0.01  # rad: no yaw in a straight run
        assert 0 <= f["confidence"] <= 100
    assert any(f["time_delta_usec"] == 400_000 for f in deltas)  # a dropped frame was spanned
    for f in distances:
        k = f["time_boot_ms"] // 200
        assert f["orientation"] == PITCH_270 and f["current_distance"] == pytest.approx(
            truth["distance_m"][frame_of[k]] * 100, abs=1)  # cm
    assert "sensor only: " in out and f"{len(deltas)} VISION_POSITION_DELTA" in out


def test_a_sensor_never_arms_and_sends_nothing_for_demands(link, sensor):
    stub = link.stub()
    connection = sensor()
    connection.start()
    assert connection.demand(0.5, 0.5, 0.5, False) is None
    connection.apply(np.ones(4), 0.2)
    connection.stop()
    skipped = connection.sense(0.0, decision(vision_valid=False, distance_valid=False))
    assert skipped.delta is None and skipped.distance is None
    assert wait_for(lambda: stub.gcs_heartbeats, 1.0)
    assert {r.type for r in stub.received} == {"HEARTBEAT"} and not stub.armed
    with pytest.raises(RovlibError, match="never arms"):
        MavlinkSensor(f"udpin:127.0.0.1:{link.port}", arm=True)


def test_sensor_only_needs_a_vehicle_and_refuses_arm(tmp_path, capsys):
    for args, message in ((["--sensor-only"], "--sensor-only needs a --vehicle"),
                          (["--sensor-only", "--vehicle", "mavlink:udpin:127.0.0.1:9", "--arm"],
                           "--sensor-only never arms")):
        assert main(["live", "--scenario", "constant-surge", "--log", str(tmp_path / "x.csv"),
                     *args]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
        assert not (tmp_path / "x.csv").exists()


def test_a_plane_through_one_corner_says_its_distance_is_uncertain():
    # Monte Carlo truth for fast's distance test (pipeline.PipelineConfig.max_distance_std): 30
    # points in a 2 x 2 cm corner of the view 0.25 m below, 1 mm of depth noise each; the axis
    # meets the fitted plane ~15 cm from them, through a tilt the points hardly tell
    rng = np.random.default_rng(12)
    xy = rng.uniform(0.10, 0.12, (30, 2))
    fits = [pipeline.bottom_plane(np.column_stack([xy, 0.25 + rng.normal(0, 1e-3, 30)]))
            for _ in range(300)]
    errors = np.array([f.distance - 0.25 for f in fits])
    stds = np.array([f.distance_std for f in fits])
    assert np.median(stds) == pytest.approx(np.std(errors), rel=0.2)
    assert np.mean(stds > 0.01 * 0.25) > 0.95  # fast would take almost none of them
    assert np.mean(np.abs(errors) > 0.02 * 0.25) > 0.2  # and many of them are wrong
