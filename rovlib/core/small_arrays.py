"""NumPy's median and 2-vector norms for the per-frame loop's small arrays: the same numbers,
bit for bit, without NumPy's generic machinery.

The ``fast`` loop (docs/benchmarks.md) takes some 20 medians a frame of 10-300 values: the
consensus scale of each IRLS step (``rovlib.vision.motion``), the bottom's plane fits and the
common row offset (``rovlib.vision.pipeline``). ``np.median`` spends most of its time on a
10 µs-scale generic path (axis handling, ``mean`` of the middle values, a NaN check through
``take``); ``median`` does the same partition and arithmetic directly (the middle value, or the
mean (a + b) / 2 of the two middle ones; NaN if any value is NaN; np.mean's signed zeros and
float32 rounding). ``norm2`` is ``np.linalg.norm(v, axis=-1)`` of image-plane vectors (the
RANSAC's 64 x 150 point errors, LK's forward-backward distances), whose reduction over an axis of
two cost 7x the instructions of sqrt(x² + y²) written out.
"""

from __future__ import annotations

import numpy as np


def median(values) -> float:
    """``np.median(values)`` (all of them, flattened) of a float array, bit for bit."""
    v = np.asarray(values)
    n = v.size
    if n == 0 or v.dtype.kind != "f":  # np.median's own warning, or its integer rules
        return np.median(v)
    if v.ndim != 1:
        v = v.ravel()
    half = n // 2
    # the last index as well, as np.median does: NaNs are partitioned to the end
    part = np.partition(v, (half, n - 1) if n % 2 else (half - 1, half, n - 1))
    if np.isnan(part[-1]):
        return part[-1]
    # np.mean's arithmetic: its sum starts from +0.0 (a -0.0 comes out as 0.0), and float32
    # values are divided in float64 by the intp count
    if n % 2:
        return 0.0 + part[half]
    return part.dtype.type((0.0 + part[half - 1] + part[half]) / np.intp(2))


def norm2(vectors) -> np.ndarray:
    """``np.linalg.norm(vectors, axis=-1)`` of (..., 2) float vectors, bit for bit: its squares
    summed (x² + y², as its reduction adds two non-negative values) and the square root."""
    v = np.asarray(vectors)
    if v.dtype.kind != "f":  # np.linalg.norm's own conversion of integers
        v = v.astype(float)
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


__all__ = ["median", "norm2"]
