"""The KLT tracking front end (``pipeline.TRACKING``, now ``FAST``) against the simulator's ground
truth on rendered flights, beside the paper's configuration on the same frames, and on bad frames
(black, noise, wrong size, a jump elsewhere) that must give invalid estimates with a reason and be
recovered from, never NaN."""

import dataclasses

import cv2
import numpy as np
import pytest

from rovlib.vision import pipeline, tracking
from rovlib.methods.stereo_vo import StereoOdometry
from rovlib.core.errors import RovlibError
from rovlib.control import missions
from rovlib.sim import recording


@pytest.fixture(scope="module")
def camera():
    return recording.build_camera()


def run(camera, frames, settings):
    p = pipeline.VisionPipeline(camera.calibration, settings)
    return [p.process(*f.images) for f in frames]


def errors(estimates, frames):
    """|twist - truth| per valid interval (N x 6) and |distance - truth| per frame with one."""
    truth = [recording.interval_twist(a, b) for a, b in zip(frames, frames[1:])]
    twist = np.array([np.abs(e.twist - t) for e, t in zip(estimates[1:], truth) if e.valid])
    distance = np.array([abs(e.distance_m - f.distance_m) for e, f in zip(estimates, frames)
                         if e.distance_valid])
    return twist.reshape(-1, 6), distance


def check_no_worse_than_paper(camera, frames, limit_m_s):
    fast, paper = run(camera, frames, pipeline.FAST), run(camera, frames, pipeline.PAPER)
    assert all(np.all(np.isfinite(e.twist)) for e in fast)
    assert not fast[0].valid and fast[0].reason == "first frame"
    valid = np.mean([e.valid for e in fast[1:]])
    assert valid >= np.mean([e.valid for e in paper[1:]]) - 0.05 and valid >= 0.9
    assert all(e.distance_valid for e in fast)
    twist_fast, d_fast = errors(fast, frames)
    twist_paper, d_paper = errors(paper, frames)
    # surge is the camera's v on this untilted rig; m/s, margins 0.5 mm/s (medians), 1 mm/s (p90)
    for i in (0, 1):
        assert np.median(twist_fast[:, i]) <= np.median(twist_paper[:, i]) + 0.0005, i
        assert np.percentile(twist_fast[:, i], 90) <= np.percentile(twist_paper[:, i], 90) + 0.001
        assert np.median(twist_fast[:, i]) <= limit_m_s
    assert np.median(twist_fast[:, 5]) <= np.median(twist_paper[:, 5]) + np.radians(0.05)  # yaw
    # distance: both within ~10 um on these frames (the tracker's noise is a little higher over
    # longer flights: fewer points, half resolution); margin 10 um
    assert np.median(d_fast) <= np.median(d_paper) + 1e-5 and np.median(d_fast) < 1e-3
    return fast


@pytest.mark.slow
def test_survey_velocity_and_distance_no_worse_than_paper(camera):
    frames = recording.fly_window(missions.scenario("survey", 0.15), 0.0, 20, camera=camera)
    fast = check_no_worse_than_paper(camera, frames, 0.005)
    assert set(fast[1].timings_ms) == {*pipeline.STAGES, "total"}
    assert fast[1].n_tracked >= 50 and fast[1].n_inliers >= 50


@pytest.mark.slow
def test_heading_step_at_50_deg_per_s_keeps_valid_estimates(camera):
    # the 0 -> 90 deg step at 30 s: yaw rate 0 to ~52 deg/s within one frame, then decaying
    frames = recording.fly_window(missions.scenario("variable-heading", 0.2), 29.6, 14,
                                  camera=camera)
    assert max(abs(f.nu[5]) for f in frames) > np.radians(45)
    # while it turns, lateral speed and pitch rate trade off (eq. 13: the same image motion),
    # for both configurations: hence the looser absolute limit
    fast = check_no_worse_than_paper(camera, frames, 0.015)
    assert all(e.valid for e in fast[1:])


@pytest.mark.slow
def test_bad_frames_are_invalid_with_a_reason_and_recovered_from(camera):
    frames = recording.fly_window(missions.scenario("survey", 0.15), 0.0, 22, camera=camera)
    rng = np.random.default_rng(3)
    height, width = frames[0].images[0].shape
    elsewhere = frames[8].eta + np.array([2.5, -1.5, 0.0, 0.0, 0.0, 2.0])  # a jump (teleport)
    jump = camera.render(elsewhere)[:2]
    bad = {3: (np.zeros((height, width), np.uint8),) * 2,
           7: tuple(rng.integers(0, 256, (height, width), dtype=np.uint8) for _ in range(2)),
           11: (np.zeros((10, 10), np.uint8),) * 2,
           15: jump}
    p = pipeline.VisionPipeline(camera.calibration, pipeline.FAST)
    truth = [recording.interval_twist(a, b) for a, b in zip(frames, frames[1:])]
    estimates = []
    for k, frame in enumerate(frames):
        e = p.process(*bad.get(k, frame.images))
        estimates.append(e)
        assert np.all(np.isfinite(e.twist)) and np.isfinite(e.distance_m)
        assert np.isfinite(e.altitude_m) and all(np.isfinite(list(e.timings_ms.values())))
        if not e.valid:
            assert np.all(e.twist == 0) and e.reason
        if not e.distance_valid:
            assert e.distance_m == 0.0 and e.altitude_m == 0.0  # never a plausible-looking number
    for k in bad:
        # the bad frame and the one after it (its previous frame was the bad one) say nothing
        assert not estimates[k].valid and not estimates[k + 1].valid, (k, estimates[k].reason)
        assert estimates[k + 2].valid, (k, estimates[k + 2].reason)  # recovered
    assert "image is 10x10" in estimates[11].reason
    for k in (3, 15):  # black frames and the jump lose the tracks, and say so
        assert "tracking lost" in estimates[k].reason, estimates[k].reason
    good = [k for k in range(1, len(frames)) if estimates[k].valid]
    assert len(good) >= len(frames) - 1 - 2 * len(bad)
    error = np.array([abs(estimates[k].twist[1] - truth[k - 1][1]) for k in good])
    assert np.median(error) < 0.005 and error.max() < 0.03  # no wild twist slipped through


def test_configurations_and_the_descriptor_baseline(camera):
    assert pipeline.FAST is pipeline.TRACKING and pipeline.FAST.tracker == "klt"
    assert pipeline.DESCRIPTOR.tracker == pipeline.PAPER.tracker == "descriptor"
    assert pipeline.PAPER.distance_range_m is None and not pipeline.PAPER.adaptive_range
    assert pipeline.PAPER.jacobian == "current" and pipeline.PAPER.detector == "orb"
    with pytest.raises(RovlibError, match="unknown tracker"):
        pipeline.VisionPipeline(camera.calibration,
                                dataclasses.replace(pipeline.FAST, tracker="sift-flow"))
    assert StereoOdometry(camera.calibration).settings is pipeline.DESCRIPTOR
    with pytest.raises(RovlibError, match="descriptor tracker"):
        StereoOdometry(camera.calibration, pipeline.FAST)


# --- the tracker's primitives, each against a truth computed here -------------------------------

def texture(shape=(288, 384), seed=4):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, shape).astype(np.float32)
    return cv2.normalize(cv2.GaussianBlur(noise, (0, 0), 2.0), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_detect_keeps_the_strongest_fast_corner_of_each_free_cell(camera):
    image = recording.fly_window(missions.scenario("survey", 0.15), 0.0, 1, camera=camera)[0].images[0]
    cell, wanted, border = 24.0, 120, 8
    # the same selection written out: cv2's FAST, one best corner per cell by a dict, held cells out
    keypoints = cv2.FastFeatureDetector_create(20, True).detect(image)
    height, width = image.shape
    # held: a point in the cells of the two strongest corners, which would otherwise be kept
    strongest = sorted((k for k in keypoints if border <= min(k.pt) and k.pt[0] < width - border
                        and k.pt[1] < height - border), key=lambda k: -k.response)[:2]
    occupied = np.array([[(int(k.pt[0] // cell) + 0.5) * cell, (int(k.pt[1] // cell) + 0.5) * cell]
                         for k in strongest])
    points, _ = tracking.detect(image, occupied, cell, wanted, threshold=20, border=border)
    best = {}
    for k in keypoints:
        x, y = k.pt
        if not (border <= x < width - border and border <= y < height - border):
            continue
        key = (int(y // cell), int(x // cell))
        if key not in best or k.response > best[key][0]:
            best[key] = (k.response, (x, y))
    for x, y in occupied:
        best.pop((int(y // cell), int(x // cell)), None)
    assert len(points) == min(wanted, len(best)) > 60
    cells = [(int(y // cell), int(x // cell)) for x, y in points]
    assert len(set(cells)) == len(points)  # one a cell
    assert not {(int(y // cell), int(x // cell)) for x, y in occupied} & set(cells)  # held: none
    # each the best of its cell, and the cells the strongest: FAST's scores are whole numbers, so
    # cells whose best ties at the cut may be taken either way, and which is not the test's
    # concern (the responses kept are)
    for key, (x, y) in zip(cells, points):
        assert (x, y) == pytest.approx(best[key][1], abs=1e-3) or \
            response_at(keypoints, x, y) == best[key][0]
    kept = sorted((best[key][0] for key in cells), reverse=True)
    assert kept == sorted((r for r, _ in best.values()), reverse=True)[:wanted]


def response_at(keypoints, x, y) -> float:
    return next(k.response for k in keypoints if abs(k.pt[0] - x) < 1e-3 and abs(k.pt[1] - y) < 1e-3)


def test_detect_threshold_follows_the_corner_count():
    image = texture((576, 768))
    found = len(cv2.FastFeatureDetector_create(20, True).detect(image))
    assert tracking.detect(image, np.empty((0, 2)), 24.0, 0, threshold=20)[1] == 20  # nothing asked
    few, many = found // 4 + 50, found // 25  # found < 4 x wanted: lower it; > 20 x wanted: raise it
    assert tracking.detect(image, np.empty((0, 2)), 24.0, few, threshold=20)[1] == 14
    assert tracking.detect(image, np.empty((0, 2)), 24.0, many, threshold=20)[1] == 27
    assert tracking.detect(image, np.empty((0, 2)), 24.0, found // 10, threshold=20)[1] == 20


def test_a_fresh_pipeline_detects_its_first_corners_at_20_dn(camera, monkeypatch):
    # FAST's first threshold is 20 DN, then it follows the corner count: a point 21 DN above its
    # ring (cv2's test is strict: brighter by more than the threshold) is taken on the first
    # frame, which a start at 21 DN would leave for later. The spy keeps what the pipeline asks.
    image = recording.fly_window(missions.scenario("survey", 0.15), 0.0, 1, camera=camera)[0]
    asked, detect = [], tracking.detect

    def spy(small, occupied, cell, wanted, threshold, **kw):
        asked.append(threshold)
        return detect(small, occupied, cell, wanted, threshold, **kw)
    monkeypatch.setattr(tracking, "detect", spy)
    pipeline.VisionPipeline(camera.calibration, pipeline.FAST).process(*image.images)
    assert asked[0] == 20
    dot = np.full((40, 40), 100, np.uint8)
    dot[20, 20] = 121
    assert detect(dot, np.empty((0, 2)), 8.0, 10, 20)[0].tolist() == [[20.0, 20.0]]
    assert len(detect(dot, np.empty((0, 2)), 8.0, 10, 21)[0]) == 0


def test_lk_patch_correlation_is_the_correlation_coefficient_of_cv2():
    rng = np.random.default_rng(3)
    first = cv2.GaussianBlur(rng.integers(0, 256, (80, 90), dtype=np.uint8), (5, 5), 1.5)
    second = rng.integers(0, 256, (80, 90), dtype=np.uint8)
    a = np.array([[20.0, 30.0], [50.0, 40.0], [60.0, 25.0]], np.float32)
    b = np.array([[25.0, 33.0], [44.0, 51.0], [30.0, 30.0]], np.float32)
    found = tracking.patch_ncc(first, second, a, b, 15)
    for (xa, ya), (xb, yb), score in zip(a.astype(int), b.astype(int), found):
        reference = cv2.matchTemplate(second[yb - 7:yb + 8, xb - 7:xb + 8].astype(np.float32),
                                      first[ya - 7:ya + 8, xa - 7:xa + 8].astype(np.float32),
                                      cv2.TM_CCOEFF_NORMED)[0, 0]
        assert score == pytest.approx(reference, abs=1e-4)
    assert tracking.patch_ncc(first, first, a, a, 15) == pytest.approx(1.0, abs=1e-5)
    flat = np.full_like(first, 120)
    assert (tracking.patch_ncc(flat, first, a, a, 15) == 0).all()  # no contrast: no match


def test_lk_drops_points_that_land_within_half_a_window_of_the_border():
    first = texture()
    second = np.roll(first, 6, axis=0)  # the scene moves 6 px down
    height, width = first.shape
    window = 21  # margin 10.5 px
    start = np.array([[150.0, 100.0], [150.0, height - 1 - 10.5 - 6 - 2.0],  # land inside
                      [150.0, height - 1 - 10.5 - 6 + 0.5],  # lands 0.5 px past the margin
                      [width - 1 - 10.5 + 0.5, 150.0]], np.float32)  # already past it (x)
    moved, ok = tracking.lk(first, second, start, None, window, 2)
    assert np.allclose(moved[:2], start[:2] + [0, 6], atol=0.05)
    assert ok.tolist() == [True, True, False, False]


def test_row_search_finds_a_known_sub_pixel_disparity_on_an_offset_row():
    # a textured image and its copy moved left by 37.3 px and down by 0.4 px: the search about a
    # guess 1.3 px off finds the disparity within a tenth of a pixel, on raw images through maps
    # as on rectified ones
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur((rng.random((300, 400)) * 255).astype(np.float32), (0, 0), 2)
    image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    right = cv2.warpAffine(image, np.float64([[1, 0, -37.3], [0, 1, 0.4]]), (400, 300),
                           flags=cv2.INTER_CUBIC)
    points = np.column_stack([rng.uniform(80, 380, 50), rng.uniform(30, 270, 50)])
    found, ok = tracking.row_search(image, right, points, np.full(50, 36.0), 0.4, 3, 11)
    assert ok.all() and np.abs(found - 37.3).max() < 0.15
    identity = tuple(np.float32(np.meshgrid(np.arange(400), np.arange(300))[k])
                     for k in (0, 1))
    through, ok2 = tracking.row_search(image, right, points, np.full(50, 36.0), 0.4, 3, 11,
                                       (identity, identity))
    assert ok2.all() and np.abs(through - found).max() < 1e-3
    # beyond the range, or on a blank patch: no match
    _, far = tracking.row_search(image, right, points, np.full(50, 30.0), 0.4, 3, 11)
    assert not far.any()
    blank = np.full_like(image, 90)
    assert not tracking.row_search(blank, blank, points, np.full(50, 36.0), 0.0, 3, 11)[1].any()


def test_detect_keeps_corners_only_where_asked_and_counts_those_for_its_threshold():
    image = texture((576, 768))
    right_half = lambda points: points[:, 0] >= 384  # noqa: E731
    points, _ = tracking.detect(image, np.empty((0, 2)), 12.0, 150, threshold=20, where=right_half)
    assert len(points) == 150 and (points[:, 0] >= 384).all()
    # where almost no corner is wanted, the count that sets the threshold is of those there
    found = len(cv2.FastFeatureDetector_create(20, True).detect(image))
    tiny = lambda points: points[:, 0] >= 760  # noqa: E731
    wanted = found // 25  # plenty over the image, too few in the strip: lower it
    assert tracking.detect(image, np.empty((0, 2)), 24.0, wanted, threshold=20)[1] == 27
    assert tracking.detect(image, np.empty((0, 2)), 24.0, wanted, threshold=20, where=tiny)[1] == 14


def test_row_search_refuses_a_match_that_another_peak_nearly_equals():
    # a floor that repeats every 8 px along the row: within +-10 px of the guess three shifts
    # match alike, and with ``distinct`` the search says so instead of taking one
    rng = np.random.default_rng(1)
    tile = cv2.GaussianBlur((rng.random((300, 8)) * 255).astype(np.float32), (0, 0), 1.0)
    image = cv2.normalize(np.tile(tile, (1, 51)), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    right = cv2.warpAffine(image, np.float64([[1, 0, -30.0], [0, 1, 0]]), image.shape[::-1])
    points = np.column_stack([rng.uniform(100, 380, 40), rng.uniform(30, 270, 40)])
    _, ok = tracking.row_search(image, right, points, np.full(40, 30.0), 0.0, 10, 11)
    assert ok.mean() > 0.9  # one of the repeats, taken
    _, ok = tracking.row_search(image, right, points, np.full(40, 30.0), 0.0, 10, 11,
                                distinct=0.1)
    assert not ok.any()
    # a texture that does not repeat passes the same test
    plain = cv2.GaussianBlur((rng.random((300, 408)) * 255).astype(np.float32), (0, 0), 1.5)
    plain = cv2.normalize(plain, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    shifted = cv2.warpAffine(plain, np.float64([[1, 0, -30.0], [0, 1, 0]]), plain.shape[::-1])
    found, ok = tracking.row_search(plain, shifted, points, np.full(40, 31.5), 0.0, 10, 11,
                                    distinct=0.1)
    assert ok.mean() > 0.9 and np.abs(found[ok] - 30.0).max() < 0.15
