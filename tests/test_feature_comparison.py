"""The comparison harness: its ground truth, its self-check, and the rovlib detectors command."""

import csv
import shutil

import cv2
import numpy as np
import pytest

from rovlib.core import data
from rovlib.studies import feature_comparison as fc
from rovlib.cli import main
from rovlib.core.images import Frame


@pytest.fixture(scope="module")
def reef():
    return data.euvp_frames((768, 576), count=2)


@pytest.fixture(scope="module")
def pool():
    return data.subvo_frames((768, 576), count=3)


@pytest.mark.slow
def test_identity_self_check_is_at_least_95_percent_for_orb_and_sift(reef):
    result = fc.compare(reef, changes=["identity"], methods=["orb", "sift"],
                        enhancements=["none", "he"], progress=False)
    assert len(result.rows) == 2 * 2 * 2
    for row in result.rows:
        assert row["matches"] > 300
        assert row["correct_share"] >= 0.95, row


def test_warped_marker_lands_where_the_homography_says():
    image = np.zeros((576, 768), np.uint8)
    cv2.circle(image, (200, 150), 6, 255, -1)
    for name in ("rotation", "scale", "viewpoint", "underwater"):
        change = fc.CHANGES[name]
        second, mask, H = fc.warp_pair(Frame("dot", image), change, np.random.default_rng(0))
        expected = H @ np.array([200, 150, 1.0])
        expected = expected[:2] / expected[2]
        bright = second > (second.max() + np.median(second)) / 2
        ys, xs = np.nonzero(bright)
        assert np.hypot(xs.mean() - expected[0], ys.mean() - expected[1]) < 0.5, name
        assert mask[int(expected[1]), int(expected[0])] == 255


def test_transfer_error_against_hand_computed_projection():
    H = np.array([[1.1, 0.05, 3], [-0.02, 0.95, -4], [1e-4, 2e-4, 1]])
    first = np.array([[10.0, 20.0], [300.0, 400.0]])
    second = np.array([[15.0, 20.0], [0.0, 0.0]])
    for p, q, error in zip(first, second, fc.transfer_error(H, first, second)):
        x, y, w = H @ [p[0], p[1], 1]
        assert error == pytest.approx(np.hypot(x / w - q[0], y / w - q[1]))


def test_photometric_changes_do_what_they_say(reef):
    image = cv2.cvtColor(reef[0].image, cv2.COLOR_BGR2GRAY)
    rng = np.random.default_rng(0)
    faded = fc.contrast_loss(image, rng, kept=0.4)
    assert faded.std() == pytest.approx(0.4 * image.std(), rel=0.02)
    noisy = fc.noise(image, rng, sigma=10.0)
    assert (noisy.astype(float) - image).std() == pytest.approx(10, rel=0.1)
    lit = fc.uneven_light(np.full((576, 768), 200, np.uint8), rng, floor=0.3)
    assert lit.max() >= 198 and lit[-1, -1] == pytest.approx(60, abs=2)


def test_warp_changes_rank_methods_as_their_designs_say(reef):
    # BRIEF is not rotation invariant, ORB (rBRIEF) is: on a 20 deg rotation ORB must win clearly
    result = fc.compare(reef, changes=["rotation"], methods=["orb", "brief"],
                        enhancements=["he"], progress=False)
    correct = {m: sum(r["correct_matches"] for r in result.rows if r["detector"] == m)
               for m in ("orb", "brief")}
    assert correct["orb"] > 5 * correct["brief"]


@pytest.mark.slow
def test_reference_homographies_of_the_pool_floor_chain_up(pool):
    # Independent consistency check: H(21->23) must equal H(22->23) H(21->22) on the floor.
    H12, n12 = fc.reference_homography(pool[0], pool[1])
    H23, n23 = fc.reference_homography(pool[1], pool[2])
    H13, _ = fc.reference_homography(pool[0], pool[2])
    assert min(n12, n23) > 100
    floor = np.array([[x, y] for x in range(100, 700, 100) for y in range(350, 560, 50)], float)
    chained = cv2.perspectiveTransform(floor[:, None], H23 @ H12)[:, 0]
    direct = cv2.perspectiveTransform(floor[:, None], H13)[:, 0]
    assert np.median(np.linalg.norm(chained - direct, axis=1)) < 1.5
    # the crawler drives forward (ground truth z decreases steadily), so the floor flows down
    # the image towards the camera
    assert np.median(direct[:, 1] - floor[:, 1]) > 2


@pytest.mark.slow
def test_sequence_mode_keeps_features_off_the_timestamp(pool):
    result = fc.compare(pool, mode="sequence", methods=["orb", "fast"], enhancements=["he"],
                        progress=False)
    assert len(result.rows) == 2 * 2 and not result.skipped_pairs
    method = fc.features.Method("orb")
    found = method.detect(fc.enhancement.histogram_equalisation(pool[0].image), pool[0].mask)
    x0, y0, w, h = data.SUBVO_OVERLAY
    sx, sy = 768 / 1280, 576 / 720
    in_box = (found.points[:, 0] < (x0 + w) * sx) & (found.points[:, 1] < (y0 + h) * sy)
    assert not in_box.any()
    assert all(r["correct_matches"] > 50 for r in result.rows)


def test_a_pair_without_a_plane_is_skipped_and_named(reef):
    frames = [reef[0], reef[1]]  # two unrelated photographs: no homography between them
    result = fc.compare(frames, mode="sequence", methods=["orb"], enhancements=["none"],
                        progress=False)
    assert result.rows == [] and "1.jpg -> 2.jpg" in result.skipped_pairs[0]


# --- the command --------------------------------------------------------------------------------

@pytest.fixture()
def folder(tmp_path):
    source = data.data_path("underwater_euvp", "raw")
    for name in ("1.jpg", "2.jpg"):
        shutil.copy(source / name, tmp_path / name)
    return tmp_path


def test_cli_writes_the_documented_columns(folder, tmp_path, capsys):
    out = tmp_path / "results.csv"
    assert main(["detectors", "--images", str(folder / "*.jpg"), "--out", str(out),
                 "--enhance", "none,he", "--detectors", "orb,fast", "--changes",
                 "identity,blur", "--size", "768x576"]) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 2 * 2 * 2 * 2
    assert list(rows[0])[:11] == ["image", "pair", "enhancement", "detector", "keypoints",
                                  "keypoints_second", "matches", "correct_matches",
                                  "correct_share", "detect_ms", "match_ms"]
    identity = [r for r in rows if r["pair"] == "identity"]
    assert all(int(r["correct_matches"]) == int(r["matches"]) > 100 for r in identity)
    assert "wrote" in capsys.readouterr().out


def test_cli_names_and_skips_an_unreadable_file_and_survives_a_blank_image(folder, tmp_path,
                                                                          capsys):
    (folder / "3.jpg").write_bytes((folder / "1.jpg").read_bytes()[:2000])  # truncated
    cv2.imwrite(str(folder / "4.png"), np.full((576, 768), 77, np.uint8))  # blank
    out = tmp_path / "r.csv"
    assert main(["detectors", "--images", str(folder / "*"), "--out", str(out),
                 "--detectors", "orb", "--enhance", "he", "--changes", "identity"]) == 0
    err = capsys.readouterr().err
    assert "3.jpg" in err and "skipped" in err
    rows = {r["image"]: r for r in csv.DictReader(out.open())}
    assert set(rows) == {"1.jpg", "2.jpg", "4.png"}
    assert rows["4.png"]["keypoints"] == "0" and rows["4.png"]["correct_share"] == ""


@pytest.mark.parametrize("extra, message", [
    (["--images", "/nowhere/*.jpg"], "no images match '/nowhere/*.jpg'"),
    (["--detectors", "orb,surfy"], "unknown method 'surfy'; known: sift, surf, brisk, orb"),
    (["--enhance", "gamma"], "unknown enhancement 'gamma'; known: none, he, clahe"),
    (["--changes", "twist"], "unknown change 'twist'; known: identity, rotation"),
    (["--tolerance", "0"], "tolerance must be positive"),
])
def test_cli_bad_input_is_one_line_and_writes_nothing(folder, tmp_path, capsys, extra, message):
    out = tmp_path / "never.csv"
    args = ["detectors", "--images", str(folder / "*.jpg"), "--out", str(out),
            "--changes", "identity", "--detectors", "orb"]
    code = main(args + extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("rovlib: error: ") and message in err[-1]
    assert not out.exists() and not list(tmp_path.glob(".never.csv*"))


def test_cli_only_unreadable_files_is_an_error(tmp_path, capsys):
    (tmp_path / "bad.jpg").write_bytes(b"not a jpeg")
    code = main(["detectors", "--images", str(tmp_path / "*.jpg"), "--out",
                 str(tmp_path / "r.csv")])
    assert code == 2 and "none of the 1 image files could be read" in capsys.readouterr().err
    assert not (tmp_path / "r.csv").exists()


def test_cli_list_reports_surf_state(capsys):
    assert main(["detectors", "--list"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert set(lines) == set(fc.features.METHODS)
    assert "descriptor brief" in lines["fast"]
