"""Argument types and checks that more than one subcommand takes."""

from __future__ import annotations

import argparse

from rovlib.core.errors import RovlibError


def _range(text: str) -> tuple[float, float]:
    parts = text.split(":")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not NEAR:FAR in metres") from None
    if len(values) == 1:
        values *= 2
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not NEAR:FAR in metres")
    return values[0], values[1]


def _numbers(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers")


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(p) for p in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT in pixels") from None
    return width, height


def _seed(text: str) -> int:
    """A random seed: numpy's generators take whole numbers from 0 (a negative one raised deep
    inside them)."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: a seed is a whole number from 0")
    return seed


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,W,H in pixels") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: width and height must be positive")
    return x, y, w, h


def _check_first_pair(pair, calibration, calib_path) -> None:
    """Before a run: the first pair, if it can be read, must be of the calibration's size, else
    one line naming the file (a frame that cannot be read, or a later one of another size, is
    a row without an estimate that says why, as in the run itself)."""
    from rovlib.core.images import read_gray

    for side, path in zip(("left", "right"), pair):
        try:
            height, width = read_gray(path).shape
        except RovlibError:
            continue
        if (width, height) != tuple(calibration.image_size):
            raise RovlibError(f"{side} image {path} is {width}x{height}, but the calibration "
                              f"{calib_path} is for {calibration.image_size[0]}x"
                              f"{calibration.image_size[1]}")


def _check_tum(path) -> None:
    """Before a run: a TUM trajectory's folder must exist."""
    from pathlib import Path

    if path and not Path(path).resolve().parent.is_dir():
        raise RovlibError(f"folder {Path(path).parent} for the TUM trajectory does not exist")

