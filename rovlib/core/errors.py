"""The one exception type a user's mistake raises, and the checks that raise it.

Every message names the parameter, file or view at fault, so the command line can print it as a
single line (``rovlib: error: ...``) and exit non-zero instead of showing a traceback.
"""

from __future__ import annotations

import math

import numpy as np


class RovlibError(ValueError):
    """A user-facing error: bad argument, unreadable file, impossible configuration."""


def require_positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise naming ``name``."""
    number = as_finite(name, value)
    if not number > 0:
        raise RovlibError(f"{name} must be positive, got {value!r}")
    return number


def require_non_negative(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and >= 0, else raise naming ``name``."""
    number = as_finite(name, value)
    if number < 0:
        raise RovlibError(f"{name} must not be negative, got {value!r}")
    return number


def as_finite(name: str, value: float) -> float:
    """Return ``value`` as a finite float, else raise naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise RovlibError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise RovlibError(f"{name} must be finite, got {value!r}")
    return number


def finite_array(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float array of ``shape`` with only finite entries, else raise naming
    ``name``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RovlibError(f"{name} must be numbers, got {value!r}") from None
    if shape is not None and array.shape != shape:
        raise RovlibError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise RovlibError(f"{name} must be finite, got {array.tolist()!r}")
    return array


def finite_vector(name: str, value, length: int) -> np.ndarray:
    """``value`` flattened to ``length`` finite floats (any nesting), else raise naming
    ``name``."""
    try:
        vector = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise RovlibError(f"{name} must be {length} numbers, got {value!r}") from None
    if vector.size != length or not np.all(np.isfinite(vector)):
        raise RovlibError(f"{name} must be {length} finite numbers, got {value!r}")
    return vector


def read_yaml(path, what: str):
    """The YAML document in the file ``path`` (any type: the caller checks its shape), or a
    RovlibError naming ``what`` and the file when it cannot be read or is not YAML."""
    import yaml
    from pathlib import Path

    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise RovlibError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise RovlibError(f"{what} {path} is not YAML: {str(exc).splitlines()[0]}") from None


def name_list(names, kind: str, known) -> list[str]:
    """Names from a comma-separated string or a list, blanks dropped; none at all is an error
    that lists the ``known`` names of this ``kind`` (checking each name is the caller's)."""
    items = names.split(",") if isinstance(names, str) else [str(n) for n in names]
    items = [n.strip() for n in items if n.strip()]
    if not items:
        raise RovlibError(f"no {kind} given; known: {', '.join(known)}")
    return items
