"""The vision pipeline and rovlib odometry: all six velocities and the distance against the
simulator's ground truth over flights that turn, pitch, roll and change their distance; where the
block-matching score matters; and thousands of bad frames that must neither crash it nor leak NaN."""

import csv
import dataclasses

import cv2
import numpy as np
import pytest

from rovlib.calibration import formats as calibration_io
from rovlib.estimation import odometry
from rovlib.vision import pipeline
from rovlib.methods.stereo_vo import StereoOdometry
from rovlib.calibration.rectification import pair_files
from rovlib.cli import main
from rovlib.core.errors import RovlibError
from rovlib.calibration.geometry import mount_rotation
from rovlib.control import missions
from rovlib.sim import recording
from rovlib.sim.camera import simulated_calibration

# Rendered windows of flights (scenario, speed m/s, start s, frames), rendered once per module:
WINDOWS = {
    # combined's step at 30 s: heading 0 -> 90 deg (yaw up to 0.92 rad/s), surge 0 -> 0.2 m/s and
    # distance 0.40 -> 0.59 m at once; the vehicle pitches (p up to 0.24 rad/s) and rolls (q up
    # to 0.1 rad/s) as it accelerates
    "turn": ("combined", 0.2, 29.6, 22),
    # survey's step at 30 s: heading +10 -> 0 deg (0.24 rad/s), distance 0.40 -> 0.51 m at 0.15 m/s
    "survey": ("survey", 0.15, 29.6, 20),
}
COMPONENTS = ("u", "v", "w", "p", "q", "r")
# Tolerances (median, p90) of |estimate - truth| per component, mm/s for u, v, w, mrad/s for
# p, q, r, um for the distance: about 2.5 x what each configuration achieved on the window
# (printed by the test; see the comments, measured median/p90). The paper's configuration
# linearises at the first frame (jacobian "current"), which costs it most in the fast turn.
TOLERANCES = {
    ("fast", "turn"): {  # measured u 1.0/4.8 v 1.3/4.6 w 0.16/1.4 p 2.2/9.1 q 2.5/8.8 r 0.5/4.6
        "u": (2.5, 12), "v": (3.5, 12), "w": (0.5, 3.5), "p": (5.5, 23), "q": (6, 22),
        "r": (1.2, 12), "distance": (45, 110)},  # d 18/44 um
    ("fast", "survey"): {  # u 0.7/4.5 v 0.9/2.5 w 0.28/0.7 p 2.2/5.8 q 1.7/10 r 0.26/0.6
        "u": (2, 11), "v": (2.5, 6), "w": (0.7, 1.8), "p": (5.5, 15), "q": (4, 25),
        "r": (0.7, 1.5), "distance": (25, 55)},  # d 10/22 um
    ("paper", "turn"): {  # u 8.6/38 v 1.9/29 w 3.6/23 p 7.1/27 q 14/43 r 6.4/45
        "u": (22, 95), "v": (5, 75), "w": (9, 60), "p": (18, 70), "q": (35, 110),
        "r": (16, 110), "distance": (25, 80)},  # d 10/32 um
    ("paper", "survey"): {  # u 2.4/4.9 v 4.3/9.2 w 0.8/1.4 p 6.8/16 q 3.6/10 r 1.0/3.2
        "u": (6, 12), "v": (11, 23), "w": (2, 3.5), "p": (17, 41), "q": (9, 25),
        "r": (2.5, 8), "distance": (16, 42)},  # d 6/17 um
    ("stereo-vo", "turn"): {  # u 9.0/28 v 10/21 w 1.9/6.0 p 21/51 q 14/29 r 1.3/3.4
        "u": (22, 70), "v": (26, 55), "w": (5, 15), "p": (50, 125), "q": (35, 72),
        "r": (3.5, 8.5), "distance": (25, 80)},  # d 10/32 um
}
MAKERS = {"fast": lambda c: pipeline.VisionPipeline(c, pipeline.FAST),
          "paper": lambda c: pipeline.VisionPipeline(c, pipeline.PAPER),
          "stereo-vo": StereoOdometry}


@pytest.fixture(scope="module")
def camera():
    return recording.build_camera()


@pytest.fixture(scope="module")
def windows(camera):
    return {name: recording.fly_window(missions.scenario(s, speed), start, n, camera=camera)
            for name, (s, speed, start, n) in WINDOWS.items()}


@pytest.fixture(scope="module")
def survey(windows, camera, tmp_path_factory):
    """The survey window written as a recording folder (PNGs, calib.yaml, truth.csv)."""
    out = tmp_path_factory.mktemp("survey")
    for side in ("left", "right"):
        (out / side).mkdir()
    for k, frame in enumerate(windows["survey"]):
        for side, image in zip(("left", "right"), frame.images):
            assert cv2.imwrite(str(out / side / f"{k:04d}.png"), image)
    camera.calibration.save(out / "calib.yaml")
    recording.write_truth(recording.truth_rows(windows["survey"]), out / "truth.csv")
    return out


def scale(column):
    return 1e6 if column == "distance" else 1e3  # m -> um; m/s -> mm/s, rad/s -> mrad/s


def check_against_truth(column, error, true, tolerance, label):
    """|error| within (median, p90) tolerances (mm/s, mrad/s, um), and the true signal far
    outside them: zeroing the column, or a constant in place of the distance, would fail."""
    e = np.abs(error) * scale(column)
    median, p90 = np.median(e), np.percentile(e, 90)
    signal = np.ptp(true) if column == "distance" else np.median(np.abs(true))
    print(f"{label} {column}: median {median:.2f} p90 {p90:.2f} (tolerance {tolerance}); "
          f"true {'range' if column == 'distance' else 'median'} {signal * scale(column):.1f}")
    assert median <= tolerance[0] and p90 <= tolerance[1], (label, column, median, p90)


@pytest.mark.slow
@pytest.mark.parametrize("config, window", list(TOLERANCES),
                         ids=[f"{c}-{w}" for c, w in TOLERANCES])
def test_six_velocities_and_distance_against_ground_truth(windows, camera, config, window):
    frames = windows[window]
    tolerance = TOLERANCES[config, window]
    truth = np.array([recording.interval_twist(a, b) for a, b in zip(frames, frames[1:])])
    distance = np.array([f.distance_m for f in frames])
    # the window holds what it is for: the distance moves by several cm, the camera turns
    assert np.ptp(distance) > 0.1 and np.abs(truth[:, 5]).max() > 0.2
    p = MAKERS[config](camera.calibration)
    estimates = [p.process(*f.images) for f in frames]
    assert all(e.distance_valid for e in estimates)
    # fast calls a twist it cannot pin down invalid (standard error > 10 mm/s): at the turn's peak
    # (0.9 rad/s, 10 deg a frame) two intervals, which without that test were 22 and 29 mm/s off
    valid = np.array([e.valid for e in estimates[1:]])
    doubted = [e.reason for e in estimates[1:] if not e.valid]
    assert all(r.startswith("speed uncertain") for r in doubted), doubted
    assert valid.mean() >= (0.9 if config == "fast" else 1.0), doubted
    twist = np.array([e.twist for e in estimates[1:]])
    for i, column in enumerate(COMPONENTS):
        check_against_truth(column, (twist[:, i] - truth[:, i])[valid], truth[valid, i],
                            tolerance[column], f"{config}/{window}")
    check_against_truth("distance", np.array([e.distance_m for e in estimates]) - distance,
                        distance, tolerance["distance"], f"{config}/{window}")


@pytest.mark.slow
def test_odometry_rows_against_the_recorded_truth(survey):
    """rovlib odometry over PNG files: each row k holds the twist k -> k+1 and frame k's distance,
    as truth.csv does."""
    calibration = calibration_io.load(survey / "calib.yaml")
    rows = odometry.run(pair_files(str(survey / "left/*.png"), str(survey / "right/*.png")),
                        calibration)
    truth = recording.read_truth(survey / "truth.csv")
    assert len(rows) == len(truth["t"]) == 19
    assert np.allclose([r["t"] for r in rows], truth["t"] - truth["t"][0])
    assert all(r["valid"] and r["distance_valid"] for r in rows)
    tolerance = TOLERANCES["fast", "survey"]
    for column in (*COMPONENTS, "distance_m"):
        name = column.removesuffix("_m")
        check_against_truth(name, np.array([r[column] for r in rows]) - truth[column],
                            truth[column], tolerance[name], "odometry")
    surge = np.array([r["surge_m_s"] for r in rows])
    assert np.allclose(surge, -np.array([r["v"] for r in rows]))  # untilted: surge = -v_camera
    assert all(np.isfinite(list(r[c] for c in odometry.COLUMNS)).all() for r in rows)


@pytest.mark.slow
def test_the_block_matching_score_decides_the_stereo_matches_where_it_is_used(windows, camera):
    """``--match``: under ``paper`` (and the descriptor front end) the score picks every
    feature's counterpart along the row; the three scores keep different matches and each
    measures the distance to truth. Under ``fast`` the right-image points are tracked by LK,
    and the score only seeds the tracks (first frame, after a loss): with the right camera 25 %
    brighter all three seed them, since ``fast`` equalises each image (CLAHE); without that,
    sqdiff (not gain-invariant) finds no seed, and the pipeline measures nothing."""
    frames = windows["survey"][6:16]
    distance = np.array([f.distance_m for f in frames])
    assert np.ptp(distance) > 0.05
    counts = {}
    for method in ("ccoeff", "ccorr", "sqdiff"):
        settings = dataclasses.replace(pipeline.PAPER, match_method=method)
        p = pipeline.VisionPipeline(camera.calibration, settings)
        estimates = [p.process(*f.images) for f in frames]
        counts[method] = [e.n_stereo for e in estimates]
        check_against_truth("distance", np.array([e.distance_m for e in estimates]) - distance,
                            distance, (16, 42), f"paper/{method}")  # measured 6-8/11-19 um
    assert counts["ccoeff"] != counts["ccorr"] and counts["ccoeff"] != counts["sqdiff"]
    assert counts["ccorr"] != counts["sqdiff"]
    for enhancement, method in [("clahe", m) for m in ("ccoeff", "ccorr", "sqdiff")] + \
            [("none", "sqdiff")]:
        p = pipeline.VisionPipeline(camera.calibration, dataclasses.replace(
            pipeline.FAST, match_method=method, enhancement=enhancement))
        estimates = [p.process(f.images[0], cv2.convertScaleAbs(f.images[1], alpha=1.25))
                     for f in frames]
        valid = [e.valid for e in estimates[1:]]
        if enhancement == "none":
            assert not any(valid[:4]) and max(e.n_stereo for e in estimates[:5]) < 20
        else:
            assert all(valid)
            error = np.abs([e.distance_m - f.distance_m for e, f in zip(estimates, frames)])
            print(f"fast/{method}, right camera brighter: distance median {np.median(error) * 1e6:.0f} um")
            assert np.median(error) < 2.5e-4, method  # measured 90-100 um: LK across exposures


@pytest.fixture(scope="module")
def small():
    """A 160 x 120 rig: the pipeline does not care about resolution, and bad frames run fast."""
    return simulated_calibration(image_size=(160, 120), focal_px=180.0)


@pytest.mark.slow
def test_thousands_of_bad_frames_never_crash_or_leak_nan(small):
    rng = np.random.default_rng(0)
    p = pipeline.VisionPipeline(small, pipeline.FAST)
    size = (120, 160)
    texture = cv2.GaussianBlur(rng.integers(0, 256, size, dtype=np.uint8), (0, 0), 1.0)
    makers = [
        lambda: (np.zeros(size, np.uint8),) * 2,  # black
        lambda: (np.full(size, 255, np.uint8),) * 2,  # saturated
        lambda: (rng.integers(0, 256, size, dtype=np.uint8),
                 rng.integers(0, 256, size, dtype=np.uint8)),  # noise only, unrelated
        lambda: (np.tile(np.linspace(0, 255, 160, dtype=np.uint8), (120, 1)),) * 2,  # featureless
        lambda: (texture, np.roll(texture, -5, axis=1)),  # negative disparity everywhere
        lambda: (texture, texture),  # zero disparity (bottom at infinity)
        lambda: (texture, np.roll(texture, 12, axis=1)),  # a plausible pair
        lambda: (np.zeros((10, 10), np.uint8),) * 2,  # wrong size
        lambda: (texture, texture[:, :100]),  # mismatched sizes
        lambda: (texture.astype(np.float32), texture.astype(np.float32)),  # wrong type
        lambda: (_line_only(rng, size),) * 2,  # features on one line: collinear
    ]
    reasons = set()
    for k in range(2200):
        left, right = makers[rng.integers(len(makers))]()
        estimate = p.process(left, right)
        assert np.all(np.isfinite(estimate.twist))
        assert np.isfinite(estimate.distance_m) and np.isfinite(estimate.altitude_m)
        if not estimate.valid:
            assert np.all(estimate.twist == 0)
        reasons.add(estimate.reason.split(" (")[0].split(":")[0])
    assert any("usable points" in r for r in reasons)
    assert any("image is" in r for r in reasons)  # size mismatch named


def _line_only(rng, size):
    image = np.full(size, 90, np.uint8)
    image[58:62] = rng.integers(0, 256, (4, size[1]), dtype=np.uint8)
    return image


def test_calibration_missing_a_key_is_named(tmp_path):
    path = tmp_path / "calib.yaml"
    simulated_calibration().save(path)
    text = path.read_text().split("\n")
    start = next(i for i, line in enumerate(text) if line.startswith("P2:"))
    end = next(i for i in range(start + 1, len(text)) if text[i] and not text[i].startswith(" "))
    path.write_text("\n".join(text[:start] + text[end:]))
    with pytest.raises(RovlibError, match="no matrix 'P2'"):
        calibration_io.load(path)


@pytest.mark.slow
def test_cli_writes_the_contract_and_refuses_bad_input(survey, tmp_path, capsys):
    out = tmp_path / "est.csv"
    args = ["odometry", "--left", str(survey / "left/*.png"), "--right",
            str(survey / "right/*.png"), "--calib", str(survey / "calib.yaml"), "--out", str(out)]
    assert main(args) == 0
    with open(out, newline="") as file:
        header = next(csv.reader(file))
    assert header[:12] == list(odometry.COLUMNS)
    assert "valid velocity" in capsys.readouterr().out
    for extra, message in ((["--calib", str(tmp_path / "none.yaml")], "does not exist"),
                           (["--left", str(tmp_path / "*.png")], "no left images"),
                           (["--out", str(tmp_path / "x.txt")], "must end in .csv")):
        bad = list(args)
        option = extra[0]
        bad[bad.index(option) + 1] = extra[1]
        assert main(bad) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("rovlib: error:") and message in err


# --- the pipeline's own geometry, each against a truth written out here --------------------------

def left_camera_plane(camera, distance_m, rng, n=200):
    """Points of a flat bottom ``distance_m`` along the left optical axis, in the rectified frame
    the pipeline triangulates in (a point P of the real left camera is R1 P there)."""
    p = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    x, y = rng.uniform(-0.15, 0.15, n), rng.uniform(-0.12, 0.12, n)
    real = np.column_stack([x, y, np.full(n, distance_m)])
    return p, real @ p.R1.T


def test_distance_is_the_bottom_plane_along_the_optical_axis_despite_wrong_disparities(camera):
    rng = np.random.default_rng(5)
    p, rect = left_camera_plane(camera, 0.45, rng)
    wrong = rng.choice(len(rect), 80, replace=False)  # 40 % wrong disparities: far nearer or farther
    rect[wrong] *= rng.choice([0.3, 0.5, 1.8, 2.6], len(wrong))[:, None]
    distance, altitude, ok = p._distance(rect)
    assert ok and abs(distance - 0.45) < 1e-9 and abs(altitude - 0.45) < 1e-9
    # invalid is reported as 0, never a plausible distance: too few points, or a plane seen
    # edge-on (a wall along the optical axis: no bottom to measure along it)
    assert p._distance(rect[:pipeline.MIN_PLANE_POINTS - 1]) == (0.0, 0.0, False)
    wall = np.column_stack([np.full(200, 0.1), rng.uniform(-0.1, 0.1, 200), rng.uniform(0.3, 0.6, 200)])
    assert p._distance(wall @ p.R1.T) == (0.0, 0.0, False)


def test_disparity_plane_is_fitted_through_the_inliers(camera):
    # 1/Z is affine in the image for a flat bottom, so disparity = a x + b y + c exactly
    rng = np.random.default_rng(6)
    rect = rng.uniform([0, 0], [767, 575], (150, 2))
    truth = np.array([0.02, -0.05, 180.0])
    disparity = rect @ truth[:2] + truth[2] + 0.05 * rng.standard_normal(150)
    # 10 % mismatches along the row; two rounds of 3-MAD rejection hold up to about that (at 15 %
    # the first fit's bias survives: 1.2 px at the centre, measured), enough for LK's first guess
    disparity[:15] += rng.uniform(15, 40, 15)
    p = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    fitted = p._plane(rect, disparity)
    centre = np.array([383.5, 287.5, 1.0])
    assert abs(centre @ fitted - centre @ truth) < 0.1 and np.abs(fitted[:2] - truth[:2]).max() < 2e-4


@pytest.mark.slow
def test_the_stereo_search_narrows_to_the_last_bottom(windows, camera):
    # DESCRIPTOR narrows the row search to the depths of the previous frame (adaptive_range)
    frames = windows["survey"][:2]
    p = pipeline.VisionPipeline(camera.calibration, pipeline.DESCRIPTOR)
    for frame in frames:
        p.process(*frame.images)
    lo, hi = p._search_range()
    true_disparity = p.baseline * p.f / frames[-1].distance_m
    configured = p.disparity_range
    assert lo <= true_disparity <= hi
    assert hi - lo < 0.5 * (configured[1] - configured[0]), ((lo, hi), configured)


def test_a_narrowed_range_a_few_px_wide_falls_back_to_the_configured_one(camera):
    # d = b f / Z (written out): a bottom 1.8 m away is at ~48 px, below the configured 0.15-1.2 m
    # range (63-637 px); its +-30 % in depth overlaps that range by a sliver of a few px at the
    # near end, too narrow to hold a bottom's matches, so the configured range is searched
    from types import SimpleNamespace
    p = pipeline.VisionPipeline(camera.calibration, pipeline.DESCRIPTOR)
    configured = p.disparity_range
    bf = p.f * p.baseline
    assert bf / 1.8 < configured[0] < bf * 1.3 / 1.8 + 4 and configured[0] >= 2
    p._previous = SimpleNamespace(depth=np.full(100, 1.8))
    assert p._search_range() == configured
    assert p._near_last(np.full(100, bf / 1.8)) == configured  # the row search's, from guesses
    # a bottom inside the range (0.5 m, 173 px) narrows it about its disparity
    p._previous = SimpleNamespace(depth=np.full(100, 0.5))
    for lo, hi in (p._search_range(), p._near_last(np.full(100, bf / 0.5))):
        assert configured[0] <= lo < bf / 0.5 < hi <= configured[1]
        assert hi - lo < 0.6 * bf / 0.5  # 1.3 - 1 / 1.3 = 0.53 of d, and 2 x 2 px of padding


def test_lk_stereo_matches_beyond_the_configured_range_are_not_taken(camera):
    # LK starts each stereo match at the guess clipped into the configured range and may converge
    # outside it; such a match is rejected. The bottom is 0.45 m away, d = b f / Z = 192 px (written
    # out); after a first frame with the whole range, the range is cut to end 6 px short of that
    flight = recording.fly_window(missions.envelope(0.45, 0.2), 5.0, 2, camera=camera)
    p = pipeline.VisionPipeline(camera.calibration,
                                dataclasses.replace(pipeline.FAST, distance_range_m=(0.15, 1.2)))
    p.process(*flight[0].images)
    true_disparity = p.f * p.baseline / flight[1].distance_m
    assert np.isfinite(p._klt.disparity).sum() > 50  # the guesses the LK search starts from
    hi = int(true_disparity) - 6
    p.disparity_range = (p.disparity_range[0], hi)
    p.process(*flight[1].images)
    found = p._klt.disparity[np.isfinite(p._klt.disparity)]
    assert np.all((found >= p.disparity_range[0]) & (found <= hi)), (found.max(), hi)


@pytest.mark.slow
def test_fast_flags_noise_and_blank_frames_after_good_ones_invalid(windows, camera):
    # found on the operating envelope (docs/design.md, § Out of sample): LK converges somewhere
    # on noise too; a noise pair right after good frames got a valid distance (0.47 m) from the
    # stereo LK started at the last disparities
    rng = np.random.default_rng(11)
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    frames = windows["survey"]
    for bad in ("noise", "same noise", "blank"):
        for frame in frames[:3]:
            assert vision.process(*frame.images).valid or frame is frames[0]
        for _ in range(2):
            noise = rng.integers(0, 256, frames[0].images[0].shape, dtype=np.uint8)
            pair = {"noise": (noise, rng.permutation(noise.ravel()).reshape(noise.shape)),
                    "same noise": (noise, noise),
                    "blank": (np.full_like(noise, 90), np.full_like(noise, 90))}[bad]
            estimate = vision.process(*pair)
            assert not estimate.valid and not estimate.distance_valid, (bad, estimate.reason)
            assert np.isfinite(estimate.twist).all() and np.isfinite(estimate.distance_m)


def test_fast_holds_at_close_range_against_the_rendered_truth(camera):
    # the envelope's closest cell (docs/design.md, § Out of sample): 0.2 m at 0.2 m/s, ~170 px
    # of image motion a frame, the right camera sees under half of the left image; before: 1 in
    # 8 intervals lost and the surge error 9.6 / 26 mm/s (median / p90) over 40 intervals
    flight = recording.fly_window(missions.envelope(0.2, 0.2), 5.0, 7, camera=camera)
    truth = recording.truth_rows(flight)
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    estimates = [vision.process(*frame.images) for frame in flight]
    assert all(e.valid for e in estimates[1:]), [e.reason for e in estimates]
    surge = [abs(e.twist[1] - t["v"]) * 1e3 for e, t in zip(estimates[1:], truth)]
    assert np.median(surge) < 6, surge  # measured 2.9 median over 40 intervals
    distance = [abs(e.distance_m - f.distance_m) / f.distance_m for e, f in zip(estimates, flight)]
    assert max(distance) < 0.01


def _surge_errors(flight, settings, calibration):
    """(estimates, |v - v_true| mm/s per interval) of ``settings`` over a rendered flight."""
    vision = pipeline.VisionPipeline(calibration, settings)
    estimates = [vision.process(*frame.images) for frame in flight]
    truth = recording.truth_rows(flight)
    return estimates, [abs(e.twist[1] - t["v"]) * 1e3 for e, t in zip(estimates[1:], truth)]


def test_fast_follows_a_right_camera_that_fires_late():
    # an envelope cell (docs/design.md, § Out of sample): with the right frame 10 ms late the
    # bottom has moved ~3 px along the rows between the two exposures (0.2 m/s at 0.45 m); the
    # same-row test rejected every LK match and the row search found wrong ones: 8 % of the
    # intervals valid, all of them ~200 mm/s off
    camera = recording.build_camera(recording.Rig(condition="skew-10ms"))
    flight = recording.fly_window(missions.envelope(0.45, 0.2), 5.0, 6, camera=camera)
    estimates, surge = _surge_errors(flight, pipeline.FAST, camera.calibration)
    assert all(e.valid for e in estimates[1:]), [e.reason for e in estimates]
    assert max(surge) < 5, surge  # envelope cell, 25 intervals: 0.46 / 1.04 mm/s median / p90
    true_offset = camera.calibration.P1[1, 1] * 0.2 * 0.01 / 0.45  # f v skew / Z, rectified px
    offset = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    offset.process(*flight[0].images)
    offset.process(*flight[1].images)
    assert abs(abs(offset._klt.row_offset) - true_offset) < 0.3, (offset._klt.row_offset,
                                                                   true_offset)
    strict = dataclasses.replace(pipeline.FAST, max_row_offset_px=0.0)
    estimates, surge = _surge_errors(flight, strict, camera.calibration)
    assert not all(e.valid and s < 5 for e, s in zip(estimates[1:], surge))


@pytest.mark.slow
def test_the_row_search_under_a_late_right_camera_keeps_the_distance():
    # the right frame 10 ms late at 0.2 m/s, 1 m up: the bottom is ~1.6 rows lower in it, and
    # the first frame's row search moves the right image back onto the left one's rows only. At
    # b f / Z = 86 px (written out) one px of disparity is 1.2 % of the distance; the pool floor's
    # is measured to 0.08 %
    camera = recording.build_camera(recording.Rig(condition="skew-10ms"))
    frame = recording.fly_window(missions.envelope(1.0, 0.2), 5.0, 1, camera=camera)[0]
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    estimate = vision.process(*frame.images)
    assert abs(vision._klt.row_offset) > 1.0  # the warp is used
    assert estimate.distance_m == pytest.approx(frame.distance_m, rel=0.003)


def test_phase_correlation_finds_a_known_row_shift(camera):
    frame = recording.fly_window(missions.envelope(0.45, 0.2), 5.0, 1, camera=camera)[0]
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    left = vision.rectifier.rectify(*frame.images)[0]
    for shift in (-3.0, 1.0, 1.5, 5.0):  # rectified px; the right image moved by a known warp
        moved = cv2.warpAffine(left, np.float64([[1, 0, 0], [0, 1, shift]]), left.shape[::-1],
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # within a quarter pixel (cv2's sub-pixel peak is biased at half-pixel shifts)
        assert vision._image_row_offset(left, moved) == pytest.approx(shift, abs=0.3)
    assert vision._image_row_offset(left, np.roll(left, 10, axis=0)) is None  # 10 px > 8


@pytest.mark.slow
def test_fast_takes_depth_from_the_plane_only_over_a_flat_bottom():
    # an envelope cell (docs/design.md, § Out of sample): close to a rocky bottom the right
    # camera sees under half of the left image; the disparity plane of the matched points gave
    # the rest depths off by centimetres on the rocks, and the surge error was 3.3 / 7.2 mm/s
    # (median / p90) over the envelope cell
    camera = recording.build_camera(recording.Rig(condition="relief"))
    flight = recording.fly_window(missions.envelope(0.2, 0.2), 5.0, 9, camera=camera)
    estimates, surge = _surge_errors(flight, pipeline.FAST, camera.calibration)
    assert all(e.valid for e in estimates[1:]), [e.reason for e in estimates]
    assert np.median(surge) < 2.5, surge  # envelope cell, 25 intervals: 1.34 / 2.97 mm/s
    rng = np.random.default_rng(3)
    rect = rng.uniform([0, 0], [768, 576], (60, 2))
    plane = np.array([0.01, -0.02, 190.0])
    flat = rect @ plane[:2] + plane[2] + rng.normal(0, 0.05, 60)  # the pool floor: ~0.05 px
    assert pipeline.VisionPipeline._flat(plane, rect, flat)
    assert not pipeline.VisionPipeline._flat(plane, rect, flat + rng.normal(0, 0.7, 60))


@pytest.mark.slow
def test_the_plane_fills_depth_within_a_configured_range_too():
    # 0.2 m over the flat pool floor the right camera sees under half of the left image; the
    # points it does not see take their depth from the disparity plane, which lies at b f / Z =
    # 431 px (written out), inside the configured 0.15-1.2 m (63-637 px): all of them are filled
    camera = recording.build_camera()
    flight = recording.fly_window(missions.envelope(0.2, 0.2), 5.0, 3, camera=camera)
    p = pipeline.VisionPipeline(camera.calibration,
                                dataclasses.replace(pipeline.FAST, distance_range_m=(0.15, 1.2)))
    for frame in flight:
        estimate = p.process(*frame.images)
    assert p.disparity_range[0] < p.f * p.baseline / flight[-1].distance_m < p.disparity_range[1]
    assert estimate.valid and estimate.n_stereo < 0.5 * estimate.n_features
    assert len(p._previous.depth) == estimate.n_features  # every point has a depth


@pytest.mark.slow
def test_fast_calls_a_speed_it_cannot_pin_down_invalid_not_wrong():
    # At 0.2 m over rocks at 0.3 m/s the right camera sees a strip of the left image and few
    # points agree; without the test of the twist's own standard error (motion.speed_std) some
    # intervals came out valid and 20-45 mm/s off. Wrong is beyond max(20 mm/s, 10 % of the
    # speed) = 30 mm/s here (docs/design.md § Out of sample); the intervals the test calls
    # invalid are the worse ones
    camera = recording.build_camera(recording.Rig(condition="relief"))
    flight = recording.fly_window(missions.envelope(0.2, 0.3), 5.0, 26, camera=camera)
    truth = recording.truth_rows(flight)
    errors, valid, reasons = {}, {}, {}
    for name, settings in (("fast", pipeline.FAST),
                           ("no test", dataclasses.replace(pipeline.FAST, max_speed_std=0.0))):
        vision = pipeline.VisionPipeline(camera.calibration, settings)
        estimates = [vision.process(*frame.images) for frame in flight][1:]
        # the untested twist of an interval the test calls invalid: from the same solve
        errors[name] = np.array([np.linalg.norm(e.twist[:3] - [t[c] for c in "uvw"]) * 1e3
                                 for e, t in zip(estimates, truth)])
        valid[name] = np.array([e.valid for e in estimates])
        reasons[name] = [e.reason for e in estimates if not e.valid]
    assert valid["fast"].sum() >= 15, reasons["fast"]
    assert errors["fast"][valid["fast"]].max() < 30, (errors, reasons["fast"])
    rejected = valid["no test"] & ~valid["fast"]
    assert rejected.any()
    assert np.median(errors["no test"][rejected]) > np.median(errors["fast"][valid["fast"]])
    assert any(r.startswith("speed uncertain") for r in reasons["fast"]), reasons["fast"]


@pytest.mark.slow
def test_odometry_with_the_gyro_of_imu_csv(tmp_path, capsys):
    # a recording with its inertial unit (imu.csv, 100 Hz, body axes): fast-gyro takes the
    # camera's rates from it, vision the rest; scored against the recording's truth
    folder = recording.simulate(missions.scenario("survey", 0.2), tmp_path / "rec", duration=3.0,
                                progress=False)
    truth = recording.read_truth(folder / "truth.csv")
    common = ["odometry", "--left", str(folder / "left/*.png"), "--right",
              str(folder / "right/*.png"), "--calib", str(folder / "calib.yaml")]
    errors = {}
    for config in ("fast", "fast-gyro"):
        out = tmp_path / f"{config}.csv"
        extra = ["--imu", str(folder / "imu.csv")] if config == "fast-gyro" else []
        assert main(common + ["--out", str(out), "--config", config] + extra) == 0
        rows = list(csv.DictReader(open(out)))
        valid = np.array([r["valid"] == "1" for r in rows])
        v = np.array([float(r["v"]) for r in rows])
        assert valid.mean() >= 0.9, config
        errors[config] = np.abs(v - truth["v"][:len(v)])[valid]
    assert np.median(errors["fast-gyro"]) < 3e-3 and np.median(errors["fast"]) < 3e-3
    for extra, message in (([], "needs the gyro's samples"),
                           (["--imu", str(folder / "truth.csv")], "is no imu.csv")):
        assert main(common + ["--out", str(tmp_path / "x.csv"), "--config", "fast-gyro"]
                    + extra) == 2
        assert message in capsys.readouterr().err
    assert main(common + ["--out", str(tmp_path / "x.csv"), "--imu", str(folder / "imu.csv")]) == 2
    assert "--imu is for --config fast-gyro" in capsys.readouterr().err


def test_the_gyro_noise_over_a_frame_interval_is_the_simulated_units():
    # fast-gyro's prior on the rotation: the noise of a 0.2 s mean of the gyro. Measured on the
    # simulated MEMS unit (100 Hz, at rest, no bias or walk): the std of 600 interval means
    from rovlib.sim.sensors import InertialUnit
    unit = InertialUnit(rate_hz=100.0, gyro_bias_std=0.0, gyro_bias_walk=0.0, seed=4)
    rest = np.zeros(6)
    rates = np.array([unit.read(k * unit.period, rest, rest, rest).angular_rate
                      for k in range(600 * 20)])
    means = rates.reshape(600, 20, 3).mean(axis=1)
    assert means.std() == pytest.approx(pipeline.GYRO_NOISE_STD_RAD_S, rel=0.1)


@pytest.mark.slow
def test_the_image_shift_rescue_scales_by_depth_and_its_spread_follows():
    # fast-gyro's rescue (``_shift_twist``) over the pool floor 0.45 m away at 0.2 m/s, the gyro
    # reading 0 (the true rates are ~0.01 rad/s): v = -shift Z / (f dt) against the rendered
    # truth (1-5 mm/s off, measured), and its standard error the shift's carried the same way,
    # SHIFT_STD_PX Z / (f dt) at half resolution (f / 2)
    camera = recording.build_camera()
    flight = recording.fly_window(missions.envelope(0.45, 0.2), 5.0, 4, camera=camera)
    truth = recording.truth_rows(flight)
    vision = pipeline.VisionPipeline(camera.calibration, pipeline.FAST_GYRO)
    last, checked = None, 0
    for k, frame in enumerate(flight):
        before = vision._klt
        estimate = vision.process(*frame.images, gyro=np.zeros(3) if k else None)
        if last is not None and before.twist is not None:
            depth = 0.5 * (last.distance_m + estimate.distance_m)
            twist, covariance = vision._shift_twist(before, vision._klt.small, depth)
            error = vision.R1.T @ twist[:3] - [truth[k - 1][c] for c in "uvw"]
            assert np.abs(error).max() < 0.01, error  # of 0.2 m/s
            expected = pipeline.SHIFT_STD_PX * depth / (vision.f / 2 * vision.dt)
            assert np.sqrt(np.diag(covariance)[:2]) == pytest.approx([expected] * 2, rel=1e-9)
            checked += 1
        last = estimate
    assert checked == 2


def test_interval_gyro_is_the_mean_body_rate_turned_into_the_camera():
    # 100 Hz samples of a body rate (0.1, -0.2, 0.3) rad/s; the camera tilted 30° forward
    t = np.arange(0, 1.0, 0.01)
    imu = np.column_stack([t, np.full_like(t, 0.1), np.full_like(t, -0.2), np.full_like(t, 0.3),
                           np.zeros((len(t), 3))])
    tilt = np.radians(30)
    rates = odometry.interval_gyro(imu, 7, 5.0, tilt)  # six intervals, the last after 1 s
    expected = mount_rotation(tilt).T @ np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(rates[:5], np.tile(expected, (5, 1)), atol=1e-12)
    assert np.isnan(rates[5]).all()  # beyond the samples: vision alone
    with pytest.raises(RovlibError, match="finite rows"):
        odometry.interval_gyro(imu[:, :2], 6, 5.0)
