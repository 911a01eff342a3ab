"""Image enhancement before feature detection (paper §2.1–2.2, §2.4).

Underwater images lose contrast with distance (attenuation) and gain a veil of scattered light
(backscatter); colour shifts to blue-green because red is absorbed first. The paper compared
enhancement methods by how many features were detected and correctly matched afterwards and chose
global histogram equalisation. ``METHODS`` holds the candidates, each a function from an 8-bit grey
or BGR frame to the 8-bit grey frame the detectors see:

- ``none``: grey conversion only (OpenCV's ITU-R BT.601 luma).
- ``he``: global histogram equalisation (the paper's choice; ``cv2.equalizeHist``).
- ``clahe``: contrast-limited adaptive histogram equalisation, clip 2.0 on 8 x 8 tiles
  (Zuiderveld, "Contrast limited adaptive histogram equalization", Graphics Gems IV, 1994), a common
  underwater choice because it does not amplify the veil of a uniform background as HE can.
- ``greyworld-he``: grey-world white balance (Buchsbaum, J. Franklin Inst. 310, 1980: scale each
  channel so its mean equals the mean of the three), then luma, then HE. It brings back the weak
  red channel's share of the luma; on a grey frame it is the same as ``he``.

All four cost around a millisecond on a 768 x 576 frame (``benchmarks/enhancement.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from rovlib.core.errors import RovlibError, name_list
from rovlib.core.images import check_image

CLAHE_CLIP_LIMIT = 2.0
CLAHE_TILES = (8, 8)

# One CLAHE object serves every call: creating it costs more than applying it to a frame.
_CLAHE = cv2.createCLAHE(clipLimit=CLAHE_CLIP_LIMIT, tileGridSize=CLAHE_TILES)


def to_gray(image: np.ndarray) -> np.ndarray:
    """8-bit grey from an 8-bit grey or BGR frame (grey frames are returned as they are)."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def none(image: np.ndarray) -> np.ndarray:
    """No enhancement: the grey frame."""
    return to_gray(image)


def histogram_equalisation(image: np.ndarray) -> np.ndarray:
    """Global histogram equalisation of the grey frame (the paper's method)."""
    return cv2.equalizeHist(to_gray(image))


def clahe(image: np.ndarray) -> np.ndarray:
    """Contrast-limited adaptive histogram equalisation of the grey frame."""
    return _CLAHE.apply(to_gray(image))


def grey_world(image: np.ndarray) -> np.ndarray:
    """Grey-world white balance of a BGR frame (a grey frame is returned unchanged)."""
    if image.ndim == 2:
        return image
    means = np.array(cv2.mean(image)[:3])
    if means.min() <= 0:  # a channel with no light at all cannot be balanced; leave the frame
        return image
    gains = means.mean() / means
    return cv2.transform(image, np.diag(gains))  # saturates to 0..255 like any OpenCV op


def grey_world_histogram_equalisation(image: np.ndarray) -> np.ndarray:
    """Grey-world white balance, then grey, then global histogram equalisation."""
    return cv2.equalizeHist(to_gray(grey_world(image)))


METHODS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "none": none,
    "he": histogram_equalisation,
    "clahe": clahe,
    "greyworld-he": grey_world_histogram_equalisation,
}


def enhance(image: np.ndarray, method: str = "he") -> np.ndarray:
    """The grey frame a detector sees after enhancement ``method`` (a name in ``METHODS``)."""
    return get(method)(check_image(image))


def get(method: str) -> Callable[[np.ndarray], np.ndarray]:
    """The enhancement function called ``method``, or a RovlibError listing the known names."""
    try:
        return METHODS[method]
    except KeyError:
        raise RovlibError(f"unknown enhancement {method!r}; known: {', '.join(METHODS)}") from None


def parse(names: str | list[str]) -> list[str]:
    """Enhancement names from a comma-separated string or a list, each checked."""
    items = name_list(names, "enhancement", METHODS)
    for name in items:
        get(name)
    return items
