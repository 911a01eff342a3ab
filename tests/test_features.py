"""The detector/descriptor registry: every method runs on real images, on OpenCV 4 and 5 layouts."""

import types

import cv2
import numpy as np
import pytest

from rovlib.core import data
from rovlib.vision import enhance, features
from rovlib.core.errors import RovlibError


@pytest.fixture(scope="module")
def gray():
    return enhance.enhance(data.euvp_frames((768, 576), count=1)[0].image, "he")


@pytest.mark.parametrize("name", features.available())
def test_each_available_method_finds_and_describes_real_features(name, gray):
    method = features.Method(name, max_features=300)
    found = method.detect(gray)
    assert 50 <= len(found.keypoints) <= 300
    assert len(found.descriptors) == len(found.keypoints) == len(found.points)
    assert found.descriptors.dtype == (np.uint8 if method.binary else np.float32)
    assert found.seconds > 0
    inside = (found.points >= 0).all() and (found.points[:, 0] < 768).all() and \
        (found.points[:, 1] < 576).all()
    assert inside


@pytest.mark.parametrize("name", features.available())
def test_blank_and_constant_frames_give_no_features_not_a_crash(name):
    method = features.Method(name)
    for value in (0, 128):
        found = method.detect(np.full((576, 768), value, np.uint8))
        assert found.keypoints == () and found.descriptors is None
        matches, _ = method.match(found, found)
        assert matches.shape == (0, 2)


def test_a_mask_keeps_features_out():
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (576, 768), dtype=np.uint8), (0, 0), 1.5)
    mask = np.full(texture.shape, 255, np.uint8)
    mask[:, :400] = 0
    found = features.Method("orb").detect(texture, mask)
    assert len(found.keypoints) > 100 and found.points[:, 0].min() >= 400


def test_detector_only_and_descriptor_only_methods_pair_as_documented():
    assert features.METHODS["fast"] == ("fast", "brief")
    assert features.METHODS["freak"] == ("orb", "freak")
    assert set(features.PAPER_METHODS) | {"akaze"} == set(features.METHODS)
    assert features.Method("fast+freak").detector_name == "fast"
    assert features.Method("sift").norm == cv2.NORM_L2
    assert features.Method("orb").norm == cv2.NORM_HAMMING


def test_surf_is_reported_not_crashed():
    missing = features.unavailable()
    try:
        cv2.xfeatures2d.SURF_create()
    except cv2.error as error:  # every pip build: patented, excluded
        assert "patented" in str(error)
        assert "surf" in missing and "patented" in missing["surf"]
        assert "surf" not in features.available()
        with pytest.raises(RovlibError, match="surf is unavailable"):
            features.Method("surf")
    else:
        assert "surf" not in missing


def test_factories_are_found_in_the_opencv_4_layout_too(monkeypatch):
    # OpenCV 4: BRISK/AKAZE at the top level; OpenCV 5: in xfeatures2d. Either must work.
    brisk = cv2.xfeatures2d.BRISK_create
    opencv4 = types.SimpleNamespace(BRISK_create=brisk, xfeatures2d=types.SimpleNamespace(),
                                    __version__="4.10.0")
    monkeypatch.setattr(features, "cv2", opencv4)
    assert features._factory("BRISK_create") is brisk
    with pytest.raises(RovlibError, match="has no FREAK_create"):
        features._factory("FREAK_create")


def test_ratio_test_rejects_an_ambiguous_match():
    method = features.Method("orb")
    base = np.zeros((3, 32), np.uint8)
    base[1, :4] = 0b1  # 4 bits from base[0]
    base[2, :] = 255
    first = features.Features((cv2.KeyPoint(0, 0, 1),), base[:1].copy(), 0.0)
    second = features.Features(tuple(cv2.KeyPoint(i, 0, 1) for i in range(3)), base, 0.0)
    matches, _ = method.match(first, second)
    assert matches.tolist() == [[0, 0]]  # distance 0 vs 4: clear winner
    second_tied = features.Features(second.keypoints[:2], np.vstack([base[:1], base[:1]]), 0.0)
    assert len(method.match(first, second_tied)[0]) == 0  # two equally good: ambiguous


@pytest.mark.parametrize("names, message", [
    ("orb,nope", "unknown method 'nope'; known: sift, surf"),
    ("fast+nope", "unknown descriptor 'nope'"),
    ("nope+brief", "unknown detector 'nope'"),
    ("fast+akaze", "describes akaze keypoints only"),
    ("", "no method given"),
])
def test_bad_method_names_list_what_is_known(names, message):
    with pytest.raises(RovlibError, match=message):
        features.parse(names)


def test_bad_arguments():
    with pytest.raises(RovlibError, match="max_features"):
        features.Method("orb", max_features=0)
    with pytest.raises(RovlibError, match="grey"):
        features.Method("orb").detect(np.zeros((10, 10, 3), np.uint8))
