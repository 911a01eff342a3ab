"""Which enhancement and which detector find the most correct matches in time (paper §2.1–2.2).

The paper ranked enhancement methods and detectors by the number of features detected and correctly
matched on real seabed and lakebed footage, within 150 ms for detection and matching, and chose
histogram equalisation and ORB. "Correct" needs ground truth; two kinds are used here:

- ``warps``: a real image against itself under a known change (Mikolajczyk & Schmid, TPAMI 27(10),
  2005, protocol): a homography (rotation, scale, viewpoint) and/or a photometric change an
  underwater camera suffers (contrast loss, blur, noise, uneven artificial light). A match is
  correct when the second point lies within ``tolerance`` pixels of the first point mapped by the
  homography. ``identity`` (no change at all) is the self-check of this logic.
- ``sequence``: consecutive real frames of a planar bottom (the SUBVO pool floor). The truth is the
  homography between the frames, fitted once per pair, robustly (MAGSAC++), from SIFT matches on the
  unenhanced frames (AKAZE if SIFT is missing) and the same for every method tested; a match is
  correct when it agrees with it within ``tolerance``.

Changes are applied to the second image only, before enhancement, as the camera would see them; the
enhancement is applied to both. Each row of the result is one (image pair, enhancement, method).
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm.auto import tqdm

from rovlib.vision import enhance as enhancement
from rovlib.core import tables
from rovlib.studies import cache
from rovlib.vision import features
from rovlib.core.errors import RovlibError, name_list, require_positive
from rovlib.core.images import Frame

DEFAULT_TOLERANCE_PX = 3.0
REFERENCE_MIN_INLIERS = 30
COLUMNS = ("image", "pair", "enhancement", "detector", "keypoints", "keypoints_second",
           "matches", "correct_matches", "correct_share", "detect_ms", "match_ms", "enhance_ms")


@dataclass(frozen=True)
class Change:
    """A known change from a first view to a second: a homography and a photometric effect."""

    name: str
    description: str
    homography: Callable[[int, int], np.ndarray]  # (width, height) -> 3 x 3
    photometric: Callable[[np.ndarray, np.random.Generator], np.ndarray] = lambda image, rng: image


def _about_centre(width: int, height: int, angle_deg: float = 0.0, scale: float = 1.0):
    return np.vstack([cv2.getRotationMatrix2D((width / 2, height / 2), angle_deg, scale),
                      [0, 0, 1]])


def _viewpoint(width: int, height: int, squeeze: float = 0.12):
    """The plane seen from a camera tilted about the image's x axis: the top edge shrinks."""
    source = np.float32([[0, 0], [width, 0], [width, height], [0, height]])
    target = np.float32([[squeeze * width, squeeze * height], [(1 - squeeze) * width,
                         squeeze * height], [width, height], [0, height]])
    return cv2.getPerspectiveTransform(source, target).astype(float)


def _identity(width: int, height: int):
    return np.eye(3)


def _as_float(image):
    return image.astype(np.float32)


def _to_uint8(image):
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def contrast_loss(image, rng, kept: float = 0.4, backscatter: float = 0.55):
    """Attenuation and backscatter (Jaffe-McGlamery, simplified): I' = t I + (1 - t) B.

    ``kept`` is the transmission t (the share of contrast left); ``backscatter`` the veiling light
    B as a share of full scale.
    """
    return _to_uint8(kept * _as_float(image) + (1 - kept) * 255 * backscatter)


def blur(image, rng, sigma: float = 2.0):
    """Forward scattering and defocus: a Gaussian blur of ``sigma`` pixels."""
    return cv2.GaussianBlur(image, (0, 0), sigma)


def noise(image, rng, sigma: float = 10.0):
    """Sensor noise in low light: Gaussian, ``sigma`` grey levels."""
    return _to_uint8(_as_float(image) + rng.normal(0, sigma, image.shape).astype(np.float32))


def uneven_light(image, rng, floor: float = 0.3):
    """An artificial lamp: full light at a point off centre, falling to ``floor`` at the far corner."""
    height, width = image.shape[:2]
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    cx, cy = 0.35 * width, 0.4 * height
    r2 = ((x - cx) ** 2 + (y - cy) ** 2) / ((width - cx) ** 2 + (height - cy) ** 2)  # 1 at the corner
    gain = floor + (1 - floor) * (np.exp(-3 * r2) - math.exp(-3)) / (1 - math.exp(-3))
    return _to_uint8(_as_float(image) * (gain[..., None] if image.ndim == 3 else gain))


def underwater(image, rng):
    """The photometric changes together, milder: what a second frame of a murky dive looks like."""
    image = contrast_loss(image, rng, kept=0.6)
    image = uneven_light(blur(image, rng, 1.0), rng, floor=0.5)
    return noise(image, rng, 5.0)


def _underwater_view(width: int, height: int):
    return _about_centre(width, height, 10.0, 0.9) @ _viewpoint(width, height, 0.06)


CHANGES: dict[str, Change] = {c.name: c for c in (
    Change("identity", "no change (self-check of the ground truth)", _identity),
    Change("rotation", "rotation by 20 deg about the centre", lambda w, h: _about_centre(w, h, 20)),
    Change("scale", "zoom out to 0.7", lambda w, h: _about_centre(w, h, 0, 0.7)),
    Change("viewpoint", "the plane seen 12 % more obliquely", _viewpoint),
    Change("contrast", "40 % of the contrast kept, backscatter veil", _identity, contrast_loss),
    Change("blur", "Gaussian blur, sigma 2 px", _identity, blur),
    Change("noise", "Gaussian noise, sigma 10 grey levels", _identity, noise),
    Change("uneven-light", "lamp fall-off to 30 % at the far corner", _identity, uneven_light),
    Change("underwater", "10 deg, 0.9 scale, mild obliquity, contrast loss, blur, noise, lamp",
           _underwater_view, underwater),
)}


@dataclass
class Comparison:
    """The rows of a comparison, and what could not be run (method -> reason, or pair -> reason)."""

    rows: list[dict] = field(default_factory=list)
    unavailable: dict[str, str] = field(default_factory=dict)
    skipped_pairs: list[str] = field(default_factory=list)


def parse_changes(names: str | list[str]) -> list[str]:
    """Change names from a comma-separated string or list, each checked."""
    items = name_list(names, "change", CHANGES)
    for name in items:
        if name not in CHANGES:
            raise RovlibError(f"unknown change {name!r}; known: {', '.join(CHANGES)}")
    return items


def warp_pair(frame: Frame, change: Change, rng: np.random.Generator):
    """(second image, its detection mask, homography first -> second) for a known change."""
    height, width = frame.image.shape[:2]
    H = change.homography(width, height)
    second = cv2.warpPerspective(frame.image, H, (width, height), flags=cv2.INTER_LINEAR)
    second = change.photometric(second, rng)
    # Only where the first image landed, 3 px in from the edge so no feature sits on the border.
    valid = np.full((height, width), 255, np.uint8) if frame.mask is None else frame.mask
    mask = cv2.warpPerspective(valid, H, (width, height), flags=cv2.INTER_NEAREST)
    mask = cv2.erode(mask, np.ones((7, 7), np.uint8))
    return second, mask, H


def reference_homography(first: Frame, second: Frame) -> tuple[np.ndarray, int]:
    """The robust homography first -> second of two views of a plane, and its inlier count."""
    name = "sift" if "sift" in features.available(["sift"]) else "akaze"
    method = features.Method(name, max_features=4000)
    a = method.detect(enhancement.none(first.image), first.mask)
    b = method.detect(enhancement.none(second.image), second.mask)
    pairs, _ = method.match(a, b, ratio=0.75)
    if len(pairs) < REFERENCE_MIN_INLIERS:
        raise RovlibError(f"{first.name} -> {second.name}: only {len(pairs)} {name} matches, "
                          f"too few for a reference homography")
    H, inliers = cv2.findHomography(a.points[pairs[:, 0]], b.points[pairs[:, 1]],
                                    cv2.USAC_MAGSAC, 2.0, maxIters=10000, confidence=0.9999)
    count = 0 if inliers is None else int(inliers.sum())
    if H is None or count < REFERENCE_MIN_INLIERS:
        raise RovlibError(f"{first.name} -> {second.name}: no homography with "
                          f"{REFERENCE_MIN_INLIERS} inliers ({count}): is the bottom planar?")
    return H, count


def transfer_error(H: np.ndarray, first_px: np.ndarray, second_px: np.ndarray) -> np.ndarray:
    """Distance in pixels between H applied to each first point and its second point."""
    if len(first_px) == 0:
        return np.empty(0)
    mapped = cv2.perspectiveTransform(first_px.reshape(-1, 1, 2).astype(np.float64), H)
    return np.linalg.norm(mapped.reshape(-1, 2) - second_px.reshape(-1, 2), axis=1)


def compare(frames: list[Frame], mode: str = "warps", enhancements=tuple(enhancement.METHODS),
            methods=tuple(features.METHODS), changes=tuple(CHANGES),
            tolerance: float = DEFAULT_TOLERANCE_PX, max_features: int = features.DEFAULT_MAX_FEATURES,
            seed: int = 0, progress: bool = True, on_skip=None, reuse: bool = False) -> Comparison:
    """Detect, describe and match on every pair, enhancement and method; see the module docstring.

    ``mode`` is ``warps`` (each frame against its known changes) or ``sequence`` (each frame against
    the next). Methods this OpenCV cannot run are left out and listed in ``unavailable``; a
    sequence pair without a reliable reference homography is skipped and listed in ``skipped_pairs``.
    With ``reuse`` a comparison made before by the same code on the same pixels (every frame's
    image and mask, hashed) with the same arguments is read from the result cache
    (``rovlib.studies.cache.remember``): its times are those of the run that measured them.
    """
    tolerance = require_positive("tolerance", tolerance)
    enhancements = enhancement.parse(list(enhancements))
    methods = features.parse(list(methods))
    if mode not in ("warps", "sequence"):
        raise RovlibError(f"mode must be 'warps' or 'sequence', got {mode!r}")
    if not frames:
        raise RovlibError("no frames to compare")
    if mode == "sequence" and len(frames) < 2:
        raise RovlibError("sequence mode needs at least two frames")
    changes = parse_changes(list(changes)) if mode == "warps" else []
    if reuse:  # the arguments checked: a mistake is one line, never a cache key
        described = {"feature comparison": mode, "enhancements": list(enhancements),
                     "methods": list(methods), "changes": list(changes),
                     "tolerance": float(tolerance), "max_features": int(max_features),
                     "seed": int(seed), "frames": [[f.name, _pixels(f)] for f in frames]}
        return Comparison(**cache.remember(described, lambda: asdict(compare(
            frames, mode, enhancements, methods, changes, tolerance, max_features, seed,
            progress, on_skip))))
    result = Comparison(unavailable=features.unavailable(methods))
    runnable = [features.Method(m, max_features) for m in methods if m not in result.unavailable]
    note = on_skip or (lambda message: None)

    groups = range(len(frames)) if mode == "warps" else range(len(frames) - 1)
    for index in tqdm(groups, desc=f"{mode} comparison", disable=not progress):
        first = frames[index]
        if mode == "warps":
            rng = np.random.default_rng([seed, index])
            pairs = [(name, *warp_pair(first, CHANGES[name], rng)) for name in changes]
        else:
            second = frames[index + 1]
            try:
                H, _ = reference_homography(first, second)
            except RovlibError as error:
                result.skipped_pairs.append(str(error))
                note(f"skipped pair: {error}")
                continue
            pairs = [(second.name, second.image, second.mask, H)]
        for enhance_name in enhancements:
            run = enhancement.get(enhance_name)
            gray_first = run(first.image)
            detected = {method.name: method.detect(gray_first, first.mask) for method in runnable}
            for pair_name, image, mask, H in pairs:
                started = time.perf_counter()
                gray_second = run(image)
                enhance_ms = (time.perf_counter() - started) * 1e3
                for method in runnable:
                    a = detected[method.name]
                    b = method.detect(gray_second, mask)
                    matches, match_seconds = method.match(a, b)
                    errors = transfer_error(H, a.points[matches[:, 0]], b.points[matches[:, 1]])
                    correct = int((errors <= tolerance).sum())
                    result.rows.append({
                        "image": first.name, "pair": pair_name, "enhancement": enhance_name,
                        "detector": method.name, "keypoints": len(a.keypoints),
                        "keypoints_second": len(b.keypoints), "matches": len(matches),
                        "correct_matches": correct,
                        "correct_share": correct / len(matches) if len(matches) else math.nan,
                        "detect_ms": 0.5 * (a.seconds + b.seconds) * 1e3,
                        "match_ms": match_seconds * 1e3, "enhance_ms": enhance_ms})
    return result


def _pixels(frame: Frame) -> str:
    """The SHA-256 of a frame's image and mask, their shapes and types included."""
    digest = hashlib.sha256()
    for array in (frame.image, frame.mask):
        if array is not None:
            digest.update(f"{array.shape}{array.dtype}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def summarise(rows: list[dict], by=("enhancement", "detector")) -> list[dict]:
    """Per group: means of keypoints, matches, correct matches, share correct; median times."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in by), []).append(row)
    summary = []
    for key, members in groups.items():
        def column(name):
            return np.array([m[name] for m in members], float)
        matches, correct = column("matches"), column("correct_matches")
        summary.append({**dict(zip(by, key)), "pairs": len(members),
                        "keypoints": column("keypoints").mean(), "matches": matches.mean(),
                        "correct_matches": correct.mean(),
                        "correct_share": correct.sum() / matches.sum() if matches.sum() else math.nan,
                        "detect_ms": float(np.median(column("detect_ms"))),
                        "match_ms": float(np.median(column("match_ms")))})
    return summary


def write_csv(rows: list[dict], path: str | os.PathLike) -> Path:
    """Write the comparison rows (``COLUMNS`` first) atomically."""
    return tables.write_csv(rows, path, COLUMNS)
