"""``rovlib.estimation.imu_noise``: the inertial unit's datasheet noise, the Kalibr file a user gives, and
that both IMU methods are given the same numbers, not the simulator's unit's.

The truth here is the datasheet itself, converted by hand: the ICM-20602's 4 mdps/√Hz and
100 µg/√Hz (InvenSense DS-000176) and Kalibr's units."""

import pytest

from rovlib.estimation import imu_noise
from rovlib.live import loop_settings, piloting
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.estimation.imu_noise import ImuNoise
from rovlib.sim import sensors
from rovlib.sim.camera import simulated_calibration

KALIBR = """# Kalibr imu.yaml, as allan_variance_ros writes it
rostopic: /mavros/imu/data_raw
update_rate: 50.0  # Hz
accelerometer_noise_density: 1.5e-3  # m/s^2/sqrt(Hz)
accelerometer_random_walk: 4.0e-4  # m/s^3/sqrt(Hz)
gyroscope_noise_density: 8.0e-5  # rad/s/sqrt(Hz)
gyroscope_random_walk: 3.0e-6  # rad/s^2/sqrt(Hz)
"""


def test_the_default_is_the_icm20602_datasheet_in_si_units():
    sheet = imu_noise.DATASHEET
    assert sheet is imu_noise.ICM_20602
    assert sheet.gyro_noise_density == pytest.approx(6.981e-5, rel=1e-4)
    assert sheet.accel_noise_density == pytest.approx(100e-6 * 9.80665)  # 9.807e-4 m/s²/√Hz
    assert (sheet.gyro_bias_walk, sheet.accel_bias_walk) == (1.9393e-5, 3.0e-3)  # assumed
    assert sheet.rate_hz == 100.0 and "ICM-20602" in sheet.name
    # the simulated unit (the world) keeps its own, other model: that they differ is the point
    unit = sensors.InertialUnit()
    assert unit.accel_noise_density != pytest.approx(sheet.accel_noise_density, rel=0.1)
    assert unit.gyro_noise_density != pytest.approx(sheet.gyro_noise_density, rel=0.1)


def test_a_kalibr_imu_file_is_read_as_written(tmp_path):
    path = tmp_path / "imu.yaml"
    path.write_text(KALIBR + "name: my Navigator\n")
    noise = imu_noise.load(path)
    assert noise == ImuNoise(gyro_noise_density=8.0e-5, accel_noise_density=1.5e-3,
                             gyro_bias_walk=3.0e-6, accel_bias_walk=4.0e-4, rate_hz=50.0,
                             name="my Navigator")
    path.write_text(KALIBR)
    assert imu_noise.load(path).name == "imu"  # unnamed: the file's


@pytest.mark.parametrize("text, message", [
    (KALIBR.replace("update_rate: 50.0", ""), "missing 'update_rate'"),
    (KALIBR + "gyroscope_bias: 1.0\n", "unknown key 'gyroscope_bias'"),
    (KALIBR.replace("4.0e-4", "-4.0e-4"), "accel_bias_walk must not be negative"),
    (KALIBR.replace("1.5e-3", "lots"), "accelerometer_noise_density must be a number"),
    (KALIBR.replace("1.5e-3", ".nan"), "accel_noise_density must be finite"),
    (KALIBR.replace("1.5e-3", "true"), "accelerometer_noise_density must be a number"),
    (KALIBR.replace("update_rate: 50.0", "update_rate: 0"), "rate_hz must be positive"),
    ("- 1\n- 2\n", "not a mapping"),
    ("a: [1,\n", "is not YAML"),
])
def test_a_bad_imu_file_is_one_line_naming_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "imu.yaml"
    path.write_text(text)
    with pytest.raises(RovlibError, match=message) as raised:
        imu_noise.load(path)
    assert str(path) in str(raised.value) and "\n" not in str(raised.value)


def test_live_takes_the_file_and_says_so_in_one_line(tmp_path, capsys):
    with pytest.raises(RovlibError, match="cannot read IMU noise file"):
        imu_noise.load(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("update_rate: 100\n")
    assert main(["live", "--scenario", "constant-surge", "--log", str(tmp_path / "a.csv"),
                 "--imu", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rovlib: error: IMU noise file") and err.count("\n") == 1
    assert not (tmp_path / "a.csv").exists()
    with pytest.raises(RovlibError, match="imu_noise must be a rovlib.estimation.imu_noise.ImuNoise"):
        loop_settings.LoopSettings(imu_noise={"rate_hz": 100}).check()


def test_both_imu_methods_are_given_the_same_datasheet_noise(monkeypatch):
    noise = ImuNoise(2e-4, 3e-3, 4e-5, 5e-3, 200.0, name="a user's unit")
    settings = loop_settings.LoopSettings(method="imu", imu_noise=noise)
    analogue = piloting.vision_method(settings, simulated_calibration())
    assert analogue.filter.accel_noise_density == 3e-3
    assert analogue.filter.accel_bias_walk == 5e-3
    # the defaults: the datasheet's, not the simulated unit's
    default = piloting.vision_method(loop_settings.LoopSettings(method="imu"), simulated_calibration())
    assert default.filter.accel_noise_density == imu_noise.DATASHEET.accel_noise_density
    assert default.filter.accel_noise_density != sensors.ACCEL_NOISE_DENSITY
    # ``imu_filter`` still overrides it (notebook 07 tells the filter other noise models)
    told = piloting.vision_method(loop_settings.LoopSettings(method="imu", imu_noise=noise,
                                                imu_filter={"accel_noise_density": 1e-2}),
                              simulated_calibration())
    assert told.filter.accel_noise_density == 1e-2 and told.filter.accel_bias_walk == 5e-3
    # ORB-SLAM3's monocular-inertial column: the same object reaches its settings file
    from rovlib.methods import orbslam3_mono

    given = {}

    class Recorder:
        def __init__(self, calibration, vocabulary, imu, rate, **options):
            given["imu"] = imu

    monkeypatch.setattr(orbslam3_mono, "OrbSlam3MonoImu", Recorder)
    piloting.vision_method(loop_settings.LoopSettings(method="orbslam3-mono-imu", vocabulary="unused",
                                         imu_noise=noise), simulated_calibration())
    assert given["imu"] is noise
    text = orbslam3_mono.imu_settings_text(noise, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                   [0, 0, 0, 1]])
    for line in ("IMU.NoiseGyro: 0.0002", "IMU.NoiseAcc: 0.003", "IMU.GyroWalk: 4e-05",
                 "IMU.AccWalk: 0.005", "IMU.Frequency: 200.000000"):
        assert line in text
