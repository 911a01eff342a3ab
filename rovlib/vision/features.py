"""Local-feature detectors and descriptors by name, on OpenCV 4 and 5 (paper §2.2).

The paper compared SIFT, SURF, BRISK, ORB, HARRIS, FAST, STAR, BRIEF and FREAK and chose ORB. Some of
these only detect and some only describe, so each name here is a *method*: a detector and a descriptor.

| method | detector | descriptor | why this pairing |
|---|---|---|---|
| sift, surf, brisk, orb, akaze | its own | its own | complete methods |
| harris, fast, star | Harris corners (GFTT), FAST, STAR (CenSurE) | BRIEF | detector-only methods share one cheap descriptor, so they differ only in the detector (STAR + BRIEF is Calonder et al.'s own pairing, ECCV 2010) |
| brief, freak | ORB's detector (oriented FAST, Harris-ranked, 8-level pyramid) | BRIEF, FREAK | descriptor-only methods share one detector, so they differ from ``orb`` only in the descriptor |

Any other pairing can be asked for as ``"detector+descriptor"`` (e.g. ``"fast+freak"``). Detectors
use OpenCV's default parameters; every detector keeps at most ``max_features`` keypoints, the
strongest by response, so methods are compared at the same budget (ORB and SIFT select them
themselves). Binary descriptors are matched by Hamming distance, float ones by L2.

OpenCV 5 moved BRISK, AKAZE and KAZE from ``cv2`` to ``cv2.xfeatures2d``; each factory is looked up
in both. SURF is patented and excluded from every pip build of OpenCV: ``unavailable()`` reports the
reason and ``create`` raises a RovlibError with it, nothing crashes.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from rovlib.core.errors import RovlibError, name_list
from rovlib.core.images import check_image

DEFAULT_MAX_FEATURES = 1000
LOWE_RATIO = 0.8  # Lowe (IJCV 2004): reject a match whose second-best is nearly as close


def _factory(name: str) -> Callable[..., cv2.Feature2D]:
    """``cv2.<name>`` or ``cv2.xfeatures2d.<name>``, whichever this OpenCV build has."""
    for namespace in (cv2, getattr(cv2, "xfeatures2d", None)):
        if namespace is not None and hasattr(namespace, name):
            return getattr(namespace, name)
    raise RovlibError(f"this OpenCV {cv2.__version__} has no {name} (needs opencv-contrib)")


# Detectors: name -> factory given max_features. SIFT, ORB and GFTT keep the strongest n themselves.
_DETECTORS: dict[str, Callable[[int], cv2.Feature2D]] = {
    "sift": lambda n: _factory("SIFT_create")(nfeatures=n),
    "surf": lambda n: _factory("SURF_create")(),
    "brisk": lambda n: _factory("BRISK_create")(),
    "orb": lambda n: _factory("ORB_create")(nfeatures=n),
    "akaze": lambda n: _factory("AKAZE_create")(),
    "harris": lambda n: _factory("GFTTDetector_create")(maxCorners=n, useHarrisDetector=True),
    "fast": lambda n: _factory("FastFeatureDetector_create")(),
    "star": lambda n: _factory("StarDetector_create")(),
}
_SELF_CAPPING = {"sift", "orb", "harris"}

_DESCRIPTORS: dict[str, Callable[[], cv2.Feature2D]] = {
    "sift": lambda: _factory("SIFT_create")(),
    "surf": lambda: _factory("SURF_create")(),
    "brisk": lambda: _factory("BRISK_create")(),
    "orb": lambda: _factory("ORB_create")(),
    "akaze": lambda: _factory("AKAZE_create")(),
    "brief": lambda: _factory("BriefDescriptorExtractor_create")(),
    "freak": lambda: _factory("FREAK_create")(),
}
_FLOAT_DESCRIPTORS = {"sift", "surf"}
# AKAZE's descriptor reads its own nonlinear scale space: it describes AKAZE keypoints only.
_OWN_KEYPOINTS_ONLY = {"akaze"}

METHODS: dict[str, tuple[str, str]] = {
    "sift": ("sift", "sift"),
    "surf": ("surf", "surf"),
    "brisk": ("brisk", "brisk"),
    "orb": ("orb", "orb"),
    "harris": ("harris", "brief"),
    "fast": ("fast", "brief"),
    "star": ("star", "brief"),
    "brief": ("orb", "brief"),
    "freak": ("orb", "freak"),
    "akaze": ("akaze", "akaze"),
}
PAPER_METHODS = ("sift", "surf", "brisk", "orb", "harris", "fast", "star", "brief", "freak")


@dataclass(frozen=True)
class Features:
    """Keypoints and descriptors of one frame, and the time it took to find and describe them."""

    keypoints: tuple[cv2.KeyPoint, ...]
    descriptors: np.ndarray | None  # N x D, uint8 (binary) or float32; None when N = 0
    seconds: float

    @property
    def points(self) -> np.ndarray:
        """Keypoint positions, N x 2 float32 pixels."""
        return cv2.KeyPoint_convert(self.keypoints).reshape(-1, 2) if self.keypoints else \
            np.empty((0, 2), np.float32)


class Method:
    """A detector and a descriptor by name, ready to run: ``Method("orb").detect(image)``."""

    def __init__(self, name: str, max_features: int = DEFAULT_MAX_FEATURES):
        self.name = name
        self.detector_name, self.descriptor_name = _parse(name)
        if int(max_features) < 1:
            raise RovlibError(f"max_features must be at least 1, got {max_features!r}")
        self.max_features = int(max_features)
        self._detector = _create(self.detector_name, lambda: _DETECTORS[self.detector_name](
            self.max_features))
        same = self.descriptor_name == self.detector_name
        self._descriptor = self._detector if same else _create(
            self.descriptor_name, _DESCRIPTORS[self.descriptor_name])
        self.binary = self.descriptor_name not in _FLOAT_DESCRIPTORS
        self.norm = cv2.NORM_HAMMING if self.binary else cv2.NORM_L2

    def __repr__(self) -> str:
        return f"Method({self.name!r}: {self.detector_name} + {self.descriptor_name})"

    def detect(self, gray: np.ndarray, mask: np.ndarray | None = None) -> Features:
        """Keypoints (at most ``max_features``) and descriptors of an 8-bit grey frame."""
        gray = check_image(gray, "frame")
        if gray.ndim != 2:
            raise RovlibError(f"frame must be grey (H x W) for detection, got shape {gray.shape}")
        start = time.perf_counter()
        keypoints = self._detector.detect(gray, mask)
        if self.detector_name not in _SELF_CAPPING and len(keypoints) > self.max_features:
            keypoints = sorted(keypoints, key=lambda k: -k.response)[:self.max_features]
        if keypoints:
            keypoints, descriptors = self._descriptor.compute(gray, keypoints)
        else:
            descriptors = None
        seconds = time.perf_counter() - start
        keypoints = tuple(keypoints or ())
        if not keypoints or descriptors is None or len(descriptors) == 0:
            return Features((), None, seconds)
        return Features(keypoints, descriptors, seconds)

    def match(self, first: Features, second: Features, ratio: float = LOWE_RATIO):
        """Matches first -> second passing Lowe's ratio test, and the seconds matching took.

        Returns (N x 2 int array of (first index, second index), seconds).
        """
        start = time.perf_counter()
        pairs = _ratio_matches(first.descriptors, second.descriptors, self.norm, ratio)
        return pairs, time.perf_counter() - start


def _ratio_matches(first, second, norm, ratio):
    if first is None or second is None or len(second) < 2:
        return np.empty((0, 2), int)
    matcher = cv2.BFMatcher(norm)
    candidates = matcher.knnMatch(first, second, k=2)
    pairs = [(best.queryIdx, best.trainIdx) for best, *rest in candidates
             if rest and best.distance < ratio * rest[0].distance]
    return np.array(pairs, int).reshape(-1, 2)


def _parse(name: str) -> tuple[str, str]:
    if not isinstance(name, str):
        raise RovlibError(f"method name must be a string, got {name!r}")
    key = name.strip().lower()
    if key in METHODS:
        return METHODS[key]
    if "+" in key:
        detector, descriptor = (part.strip() for part in key.split("+", 1))
        if detector not in _DETECTORS:
            raise RovlibError(f"unknown detector {detector!r} in {name!r}; known: "
                              f"{', '.join(_DETECTORS)}")
        if descriptor not in _DESCRIPTORS:
            raise RovlibError(f"unknown descriptor {descriptor!r} in {name!r}; known: "
                              f"{', '.join(_DESCRIPTORS)}")
        if descriptor in _OWN_KEYPOINTS_ONLY and detector != descriptor:
            raise RovlibError(f"the {descriptor} descriptor describes {descriptor} keypoints "
                              f"only, not {detector}'s")
        return detector, descriptor
    raise RovlibError(f"unknown method {name!r}; known: {', '.join(METHODS)} "
                      f"(or detector+descriptor)")


def _create(name: str, make: Callable[[], cv2.Feature2D]) -> cv2.Feature2D:
    reason = _unavailable_reason(name)
    if reason:
        raise RovlibError(f"{name} is unavailable in OpenCV {cv2.__version__}: {reason}")
    return make()


@functools.cache
def _unavailable_reason(name: str) -> str | None:
    """Why the detector or descriptor ``name`` cannot be created here, or None if it can."""
    make = _DETECTORS[name] if name in _DETECTORS else _DESCRIPTORS[name]
    try:
        make(DEFAULT_MAX_FEATURES) if name in _DETECTORS else make()
    except RovlibError as error:
        return str(error)
    except cv2.error as error:
        message = str(error)
        if "patented" in message.lower():
            return "patented, excluded from this build (needs OPENCV_ENABLE_NONFREE)"
        return message.strip().splitlines()[-1]
    return None


def unavailable(names=None) -> dict[str, str]:
    """Methods (default: all of ``METHODS``) that cannot run here, each with the reason."""
    result = {}
    for name in names or METHODS:
        for part in dict.fromkeys(_parse(name)):
            reason = _unavailable_reason(part)
            if reason:
                result[name] = f"{part}: {reason}"
                break
    return result


def available(names=None) -> list[str]:
    """Methods (default: all of ``METHODS``) that can run with this OpenCV build."""
    missing = unavailable(names)
    return [name for name in names or METHODS if name not in missing]


def parse(names: str | list[str]) -> list[str]:
    """Method names from a comma-separated string or a list, each checked (unknown -> error)."""
    items = [n.lower() for n in name_list(names, "method", METHODS)]
    for name in items:
        _parse(name)
    return items
