"""Enhancement methods against their textbook definitions, on real underwater images."""

import numpy as np
import pytest

from rovlib.core import data
from rovlib.vision import enhance
from rovlib.core.errors import RovlibError


@pytest.fixture(scope="module")
def reef():
    return data.euvp_frames((768, 576), count=1)[0].image


def reference_equalisation(gray):
    """Histogram equalisation as Gonzalez & Woods define it (and OpenCV documents it)."""
    hist = np.bincount(gray.ravel(), minlength=256)
    cdf = np.cumsum(hist)
    cdf_min = cdf[hist > 0][0]
    lut = np.round((cdf - cdf_min) / (gray.size - cdf_min) * 255).clip(0, 255).astype(np.uint8)
    return lut[gray]


def test_histogram_equalisation_is_the_textbook_mapping(reef):
    gray = enhance.none(reef)
    ours = enhance.enhance(reef, "he")
    assert np.abs(ours.astype(int) - reference_equalisation(gray)).max() <= 1
    # and it spreads the underwater image's narrow histogram over the full range
    assert np.ptp(ours) == 255 and np.ptp(gray) < 255
    assert ours.std() > 1.3 * gray.std()


def test_clahe_limits_the_noise_gain_that_global_equalisation_has():
    # A featureless bottom with sensor noise: HE stretches the noise to the full range, CLAHE's
    # clip limit (Zuiderveld 1994) bounds the slope of its mapping.
    rng = np.random.default_rng(1)
    flat = np.clip(128 + rng.normal(0, 2, (576, 768)), 0, 255).astype(np.uint8)
    assert enhance.enhance(flat, "he").std() > 40
    assert enhance.enhance(flat, "clahe").std() < 0.5 * enhance.enhance(flat, "he").std()


def test_clahe_maps_a_grey_level_by_its_surroundings():
    # the same grey level (100) inside a dark and inside a bright region: global HE maps both alike,
    # CLAHE, being local, maps it up among dark pixels and down among bright ones
    rng = np.random.default_rng(2)
    image = np.where(np.arange(768) < 384, 50, 150).astype(np.uint8)[None, :].repeat(576, 0)
    image = np.clip(image + rng.normal(0, 15, image.shape), 0, 255).astype(np.uint8)
    image[250:260, 150:160] = image[250:260, 600:610] = 100
    he, cl = enhance.enhance(image, "he"), enhance.enhance(image, "clahe")
    assert he[255, 155] == he[255, 605]
    assert int(cl[255, 155]) - int(cl[255, 605]) > 60


def test_grey_world_equalises_the_channel_means(reef):
    balanced = enhance.grey_world(reef)
    means = balanced.reshape(-1, 3).mean(axis=0)
    assert np.ptp(means) < 0.02 * means.mean() + 1  # rounding and saturation only
    assert np.ptp(reef.reshape(-1, 3).mean(axis=0)) > 10  # the raw photograph is colour-cast


def test_colour_method_on_a_grey_frame_is_plain_equalisation(reef):
    gray = enhance.none(reef)
    assert np.array_equal(enhance.enhance(gray, "greyworld-he"), enhance.enhance(gray, "he"))


@pytest.mark.parametrize("method", list(enhance.METHODS))
def test_every_method_returns_grey_uint8_and_survives_a_constant_frame(method, reef):
    assert enhance.enhance(reef, method).shape == reef.shape[:2]
    constant = np.full((576, 768), 90, np.uint8)
    out = enhance.enhance(constant, method)
    assert out.shape == constant.shape and out.dtype == np.uint8 and np.ptp(out) == 0


@pytest.mark.parametrize("image, named", [
    (np.zeros((10, 10), np.float32), "uint8"),
    (np.zeros((10, 10, 4), np.uint8), "shape"),
    (np.zeros((0, 10), np.uint8), "shape"),
    ([[1, 2]], "numpy array"),
])
def test_bad_images_are_refused_with_the_reason(image, named):
    with pytest.raises(RovlibError, match=named):
        enhance.enhance(image, "he")


def test_unknown_method_lists_the_known_ones():
    with pytest.raises(RovlibError, match="known: none, he, clahe, greyworld-he"):
        enhance.enhance(np.zeros((8, 8), np.uint8), "retinex")
    with pytest.raises(RovlibError, match="unknown enhancement 'x'"):
        enhance.parse("he,x")
