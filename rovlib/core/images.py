"""Reading image files and checking image arrays, with errors that name the file or the array.

Files are decoded with Pillow in full (a truncated JPEG fails here, with its name, not later inside
OpenCV). Arrays follow OpenCV's layout: H x W grey or H x W x 3 BGR, 8-bit. A 16-bit grey file
(a machine-vision camera's PNG or TIFF) is scaled to 8 bits over its full range (v / 257):
Pillow's own conversion clips it, so that all but the darkest pixels would read 255. A 32-bit
integer or floating-point file is refused, named: its range is not known.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from rovlib.core.errors import RovlibError


def read_gray(path: str | os.PathLike) -> np.ndarray:
    """An image file as 8-bit grey, or a RovlibError naming the file if it is unreadable."""
    return _read(path, "L")


def read_color(path: str | os.PathLike) -> np.ndarray:
    """An image file as 8-bit BGR (OpenCV's channel order), or a RovlibError naming the file."""
    return np.ascontiguousarray(_read(path, "RGB")[:, :, ::-1])


def check_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    """``image`` if it is a non-empty 8-bit grey (H x W) or BGR (H x W x 3) array, else RovlibError."""
    if not isinstance(image, np.ndarray):
        raise RovlibError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise RovlibError(f"{name} must be 8-bit (uint8), got {image.dtype}")
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)) or min(image.shape[:2]) == 0:
        raise RovlibError(f"{name} must be H x W grey or H x W x 3 BGR, got shape {image.shape}")
    return image


SIXTEEN_BIT_MODES = ("I;16", "I;16L", "I;16B", "I;16N")  # Pillow's 16-bit grey


def _read(path: str | os.PathLike, mode: str) -> np.ndarray:
    try:
        with Image.open(path) as image:
            image.load()  # decodes fully: a truncated file fails here, not later
            if image.mode in SIXTEEN_BIT_MODES:
                grey = np.asarray(image).astype(np.uint32)
                grey = ((grey * 255 + 32767) // 65535).astype(np.uint8)  # v / 257, rounded
                return grey if mode == "L" else np.repeat(grey[:, :, None], 3, axis=2)
            if image.mode in ("I", "F"):
                kind = "floating-point" if image.mode == "F" else "32-bit"
                raise RovlibError(f"cannot read image {path}: it is {kind} grey; rovlib reads "
                                  f"8- and 16-bit images")
            return np.asarray(image.convert(mode))
    except (OSError, SyntaxError, ValueError) as error:
        if isinstance(error, RovlibError):
            raise
        raise RovlibError(f"cannot read image {path}: {error}") from None


def frame_number(path: str | os.PathLike) -> int | None:
    """The last run of digits in a file's name without its suffix (``left/0012.png``: 12,
    ``left01.jpg``: 1), or None if it has none."""
    found = re.findall(r"\d+", Path(path).stem)
    return int(found[-1]) if found else None


def check_pair_numbers(left, right) -> None:
    """A RovlibError naming the first pair, in name order, whose left and right files are both
    numbered but differently: a frame missing on one side pairs every later frame wrongly."""
    for left_path, right_path in zip(left, right):
        numbers = frame_number(left_path), frame_number(right_path)
        if None not in numbers and numbers[0] != numbers[1]:
            raise RovlibError(f"left image {left_path} is paired with right image {right_path} "
                              f"(they come at the same place in name order) but they are "
                              f"numbered {numbers[0]} and {numbers[1]}: a frame is missing on "
                              f"one side")


def numbering_gap(paths) -> str:
    """'' if the files are numbered one by one (or not numbered); else a line naming the first
    jump, for a warning: a stereo sequence's intervals are taken as one frame period each."""
    numbers = [frame_number(p) for p in paths]
    if len(numbers) < 3 or None in numbers:
        return ""
    steps = np.diff(numbers)
    usual = int(np.median(steps))
    if usual < 1 or (steps == usual).all():
        return ""
    at = int(np.flatnonzero(steps != usual)[0])
    return (f"frame numbers jump from {Path(paths[at]).name} to {Path(paths[at + 1]).name} "
            f"({int((steps != usual).sum())} such jumps; the usual step is {usual}): a frame "
            f"missing? each interval is taken as one frame period")


@dataclass(frozen=True, eq=False)
class Frame:
    """A named 8-bit frame and the mask of where features may be detected (None: everywhere)."""

    name: str
    image: np.ndarray
    mask: np.ndarray | None = None


def ignore_mask(shape: tuple[int, int], boxes, scale=(1.0, 1.0)) -> np.ndarray | None:
    """A detection mask (255 = use) that blanks each box (x, y, w, h), scaled by (sx, sy)."""
    if not boxes:
        return None
    mask = np.full(shape[:2], 255, np.uint8)
    sx, sy = scale
    for x, y, w, h in boxes:
        if w <= 0 or h <= 0:
            raise RovlibError(f"ignore box {(x, y, w, h)} must have positive width and height")
        x0, y0 = int(np.floor(x * sx)), int(np.floor(y * sy))
        x1, y1 = int(np.ceil((x + w) * sx)), int(np.ceil((y + h) * sy))
        mask[max(y0, 0):max(y1, 0), max(x0, 0):max(x1, 0)] = 0
    return mask


def load_frames(paths, size: tuple[int, int] | None = None, ignore_boxes=(),
                on_skip=None) -> list[Frame]:
    """Frames read from ``paths`` in colour, resized to ``size`` (W, H) if given.

    ``ignore_boxes`` (x, y, w, h in the file's own pixels) are kept out of the detection mask, e.g.
    a burnt-in timestamp. An unreadable file is skipped and reported through ``on_skip(message)``
    (default: a warning); a RovlibError only if none can be read.
    """
    if size is not None:
        width, height = (int(v) for v in size)
        if width < 1 or height < 1:
            raise RovlibError(f"size must be positive WIDTHxHEIGHT, got {size!r}")
    on_skip = on_skip or (lambda message: warnings.warn(message, stacklevel=3))
    paths = [str(p) for p in paths]
    frames = []
    for path in paths:
        try:
            image = read_color(path)
        except RovlibError as error:
            on_skip(f"skipped: {error}")
            continue
        scale = (1.0, 1.0)
        if size is not None and (image.shape[1], image.shape[0]) != (width, height):
            scale = (width / image.shape[1], height / image.shape[0])
            shrinking = scale[0] * scale[1] < 1
            image = cv2.resize(image, (width, height),
                               interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_CUBIC)
        frames.append(Frame(os.path.basename(path), image,
                            ignore_mask(image.shape, ignore_boxes, scale)))
    if not frames:
        raise RovlibError(f"none of the {len(paths)} image files could be read")
    return frames
