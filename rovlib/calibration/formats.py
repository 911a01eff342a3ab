"""A rig's calibration from the files people have: one loader, each format detected.

``load(path)`` (what every ``--calib`` calls) reads

- **rovlib's own file** (``rovlib calibrate``): OpenCV FileStorage with ``K1 D1 K2 D2 R T E F R1
  R2 P1 P2 Q``, image_width, image_height, rms and, for a fisheye rig only, ``model: fisheye``
  (absent: pinhole, so every older file reads as before);
- **a minimal OpenCV FileStorage file**, what anyone's ``cv2.stereoCalibrate`` gives: the image
  size (image_width and image_height, or image_size / imageSize as [w, h]) and K1 D1 K2 D2 R T
  (M1, M2 accepted for K1, K2, as OpenCV's stereo_calib sample names them). The rest is computed
  exactly as ``rovlib calibrate`` does (``rovlib.calibration.rectification.rectified``: Bouguet's
  ``cv2.stereoRectify`` with CALIB_ZERO_DISPARITY and alpha = 0; E = [T]× R, F = K2⁻ᵀ E K1⁻¹); the
  RMS is unknown (NaN). ``model: fisheye`` there means D1, D2 are ``cv2.fisheye``'s k1..k4;
- **Kalibr's camchain.yaml** (``cam0``, ``cam1``): ``intrinsics`` [fu, fv, pu, pv],
  ``resolution`` [w, h], ``distortion_coeffs``, and cam1's ``T_cn_cnm1``, the 4 × 4 transform from
  cam0's frame to cam1's, which is rovlib's x_r = R x_l + T (docs/design.md, § Frames). The
  ``pinhole-radtan`` model is OpenCV's with k3 = 0: D = (k1, k2, r1, r2, 0), a ``pinhole`` rig.
  ``pinhole-equi`` (Kannala–Brandt) is OpenCV's ``cv2.fisheye`` model with the same four
  coefficients: D = (k1, k2, k3, k4), a ``fisheye`` rig, rectified by ``cv2.fisheye``
  (``rovlib.calibration.rectification.rectified``). Both cameras must share one model; other camera models
  (omni, ds, eucm) and distortions (fov, none) are refused, named;
- **a pair of ROS camera_info files** (what ``rovlib calibrate --ros DIR`` writes): a folder with
  ``left.yaml`` and ``right.yaml``, each with ``camera_matrix``, ``distortion_model`` plumb_bob
  (pinhole) or equidistant (fisheye, k1..k4, as ROS's image_geometry reads it),
  ``distortion_coefficients``, ``rectification_matrix`` and ``projection_matrix``. The files
  hold the rectification itself (R1, R2, P1, P2), so it is kept as written; the rig follows from
  it: x_r = R2ᵀ (R1 x_l + t′) with t′ = (P2[0,3], P2[1,3], 0) / f, so R = R2ᵀ R1 and T = R2ᵀ t′,
  and Q is OpenCV's for that rectification.

A missing or malformed key is named in the error (``RovlibError``), with the file, and so is a
value no real rig can have (``rovlib.calibration.checks``: image size, focal lengths, principal
points, distortion, rotations, baseline), checked before anything is sized by it. A number
written as a string is refused, not converted.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from rovlib.calibration import checks
from rovlib.calibration.rectification import (_MATRICES, MODELS, StereoCalibration, essential_and_fundamental,
                                rectified)
from rovlib.core.errors import RovlibError

ROS_NAMES = ("left.yaml", "right.yaml")


def load(path: str | os.PathLike) -> StereoCalibration:
    """The ``rovlib.calibration.rectification.StereoCalibration`` in ``path``: a file in one of the formats of
    the module docstring, or a folder holding a ROS camera_info pair."""
    path = Path(path)
    if path.is_dir():
        return load_ros_pair(*(path / name for name in ROS_NAMES))
    if not path.is_file():
        raise RovlibError(f"calibration file {path} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RovlibError(f"calibration file {path} cannot be read as text: {error}") from None
    if path.suffix.lower() in (".xml", ".json") or text.startswith("%YAML") or \
            "!!opencv-matrix" in text:
        return _load_filestorage(path)
    data = _yaml(path, text)
    if "cam0" in data:
        return _load_kalibr(path, data)
    if "camera_matrix" in data:
        raise RovlibError(f"calibration file {path} is one ROS camera_info file: give the folder "
                          f"with both cameras' {' and '.join(ROS_NAMES)}")
    raise RovlibError(f"calibration file {path} is neither OpenCV FileStorage (K1 D1 K2 D2 R T), "
                      f"nor Kalibr's camchain (cam0, cam1), nor ROS camera_info")


def _yaml(path: Path, text: str) -> dict:
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RovlibError(f"calibration file {path} is not YAML: "
                          f"{str(error).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise RovlibError(f"calibration file {path} is not a YAML mapping")
    return data


def _matrix(path, name, value, shape) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (any nesting of the same numbers), else a
    RovlibError naming ``name`` in ``path``. A number written as a string ("535.0") is refused:
    YAML reads it as text, and numpy would quietly turn it back into a number."""
    if not _numbers_only(value):
        raise RovlibError(f"calibration file {path}: {name} is not numbers")
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RovlibError(f"calibration file {path}: {name} is not numbers") from None
    if array.size != int(np.prod(shape)) or not np.all(np.isfinite(array)):
        raise RovlibError(f"calibration file {path}: {name} must be {' x '.join(map(str, shape))} "
                          f"finite numbers, got {array.size}")
    return array.reshape(shape)


def _numbers_only(value) -> bool:
    """Whether ``value`` is a number or a (nested) list of numbers, booleans and text excluded."""
    if isinstance(value, (list, tuple)):
        return all(_numbers_only(item) for item in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    return isinstance(value, (int, float, np.integer, np.floating)) and \
        not isinstance(value, (bool, np.bool_))


def _size(path, name, value) -> tuple[int, int]:
    size = _matrix(path, name, value, (2,))
    if not (size > 0).all() or not np.all(size == np.round(size)):
        raise RovlibError(f"calibration file {path}: {name} must be two positive whole numbers")
    return int(size[0]), int(size[1])


# A matrix node's element types (OpenCV's dt letters, one channel): every calibration matrix.
_STORAGE_TYPES = "ucwsifdh"
_STORAGE_SHAPES = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3), "T": (3, 1), "E": (3, 3),
                   "F": (3, 3), "R1": (3, 3), "R2": (3, 3), "P1": (3, 4), "P2": (3, 4),
                   "Q": (4, 4)}


def _storage_matrix(path, name, node) -> np.ndarray:
    """A ``!!opencv-matrix`` node read field by field (rows, cols, dt, data). ``FileNode.mat()``
    is never called: it trusts rows and cols, and on a node whose data disagrees with them
    (a dropped ``cols:`` line) it writes past its buffer and corrupts the heap."""
    if not node.isMap():
        raise RovlibError(f"calibration file {path}: {name} is not an OpenCV matrix")
    rows, cols, dt, data = (node.getNode(key) for key in ("rows", "cols", "dt", "data"))
    for key, field in (("rows", rows), ("cols", cols)):
        if not field.isInt() or not 1 <= int(field.real()) <= 64:
            raise RovlibError(f"calibration file {path}: {name}'s {key} must be a whole number "
                              f"from 1 to 64")
    if not dt.isString() or dt.string() not in tuple(_STORAGE_TYPES):
        raise RovlibError(f"calibration file {path}: {name}'s dt must be one of OpenCV's "
                          f"one-channel types ({', '.join(_STORAGE_TYPES)})")
    count = int(rows.real()) * int(cols.real())
    if not data.isSeq() or data.size() != count:
        raise RovlibError(f"calibration file {path}: {name}'s data must be {count} numbers "
                          f"(rows x cols), got {data.size() if data.isSeq() else 'no list'}")
    items = [data.at(i) for i in range(count)]
    if not all(item.isInt() or item.isReal() for item in items):
        raise RovlibError(f"calibration file {path}: {name}'s data is not numbers")
    matrix = np.array([item.real() for item in items], float).reshape(int(rows.real()),
                                                                      int(cols.real()))
    if name in _STORAGE_SHAPES:
        return _matrix(path, name, matrix, _STORAGE_SHAPES[name])
    return _matrix(path, name, matrix, matrix.shape)  # D1, D2: their count is _distortion's


def _storage_number(path, name, node) -> float:
    if not (node.isInt() or node.isReal()):
        raise RovlibError(f"calibration file {path}: {name} must be a number")
    return node.real()


def _load_filestorage(path: Path):
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # a YAML error escapes the binding as SystemError
        raise RovlibError(f"calibration file {path} is not OpenCV FileStorage YAML") from None
    try:
        return _read_filestorage(path, storage)
    except (cv2.error, SystemError):
        raise RovlibError(f"calibration file {path} is not OpenCV FileStorage YAML") from None
    finally:
        storage.release()


def _read_filestorage(path: Path, storage):
    def node(*names):
        for name in names:
            found = storage.getNode(name)
            if not found.empty():
                return found
        return None

    values = {}
    for name in _MATRICES:
        found = node(name, {"K1": "M1", "K2": "M2"}.get(name, name))
        if found is not None:
            values[name] = _storage_matrix(path, name, found)
    width, height = (node(k) for k in ("image_width", "image_height"))
    if width is not None and height is not None:
        size = (_storage_number(path, "image_width", width),
                _storage_number(path, "image_height", height))
    else:
        found = node("image_size", "imageSize")
        size = None if found is None else \
            _storage_matrix(path, "image_size", found) if found.isMap() else \
            [_storage_number(path, "image_size", found.at(i)) for i in range(found.size())] \
            if found.isSeq() else _storage_number(path, "image_size", found)
    rms = node("rms")
    rms = _storage_number(path, "rms", rms) if rms is not None else math.nan
    found = node("model")
    model = "pinhole" if found is None else found.string() if found.isString() else None
    if size is None:
        raise RovlibError(f"calibration file {path} has no image size (image_width and "
                          f"image_height, or image_size)")
    size = _size(path, "the image size", size)
    if model not in MODELS:
        raise RovlibError(f"calibration file {path}: model must be one of {', '.join(MODELS)} "
                          f"(absent: pinhole)")
    missing = [n for n in ("K1", "D1", "K2", "D2", "R", "T") if n not in values]
    if missing:
        raise RovlibError(f"calibration file {path} has no matrix {missing[0]!r}")
    rig = {n: values[n] for n in ("K1", "D1", "K2", "D2", "R", "T")}
    rig.update((n, _distortion(path, n, values[n], model)) for n in ("D1", "D2"))
    checks.rig(f"calibration file {path}", size, model, **rig)
    derived = [n for n in _MATRICES if n not in rig]
    if all(n in values for n in derived):  # rovlib's own file: kept as written
        return checks.rectification(f"calibration file {path}", StereoCalibration(
            image_size=size, rms=float(rms), model=model, **values))
    partial = [n for n in derived if n not in values]
    if len(partial) < len(derived):  # a rectification in part is a damaged file, not a minimal one
        raise RovlibError(f"calibration file {path} has no matrix {partial[0]!r} (it holds a "
                          f"rectification in part; a minimal file has only K1 D1 K2 D2 R T)")
    return checks.rectification(f"calibration file {path}",
                                rectified(size, rms=float(rms), model=model, **rig))


def _distortion(path, name, value, model: str = "pinhole") -> np.ndarray:
    if not _numbers_only(value):
        raise RovlibError(f"calibration file {path}: {name} is not numbers")
    array = np.asarray(value, float).ravel()
    if model == "fisheye":
        if array.size != 4 or not np.all(np.isfinite(array)):
            raise RovlibError(f"calibration file {path}: {name} must be 4 finite fisheye "
                              f"coefficients (k1, k2, k3, k4), got {array.size}")
    elif array.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(array)):
        raise RovlibError(f"calibration file {path}: {name} must be 4, 5, 8, 12 or 14 finite "
                          f"distortion coefficients (OpenCV's), got {array.size}")
    return array.reshape(1, -1)


def _key(path, data: dict, where: str, key: str):
    if not isinstance(data, dict) or key not in data:
        raise RovlibError(f"calibration file {path}: {where} has no {key!r}")
    return data[key]


def _load_kalibr(path: Path, data: dict):
    cameras = []
    for name in ("cam0", "cam1"):
        camera = _key(path, data, "the camchain", name)
        model = str(_key(path, camera, name, "camera_model"))  # Kalibr always writes it
        distortion = str(_key(path, camera, name, "distortion_model"))
        fu, fv, pu, pv = _matrix(path, f"{name}.intrinsics",
                                 _key(path, camera, name, "intrinsics"), (4,))
        size = _size(path, f"{name}.resolution", _key(path, camera, name, "resolution"))
        coefficients = _matrix(path, f"{name}.distortion_coeffs",
                               _key(path, camera, name, "distortion_coeffs"), (4,))
        if model != "pinhole":
            raise RovlibError(f"calibration file {path}: {name} is Kalibr's {model!r} camera "
                              f"model; rovlib reads pinhole cameras only")
        K = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
        if distortion in ("equidistant", "equi", "fisheye"):
            lens, D = "fisheye", coefficients.reshape(1, 4)  # k1, k2, k3, k4 (cv2.fisheye's)
        elif distortion in ("radtan", "radial-tangential", "plumb_bob"):
            lens, D = "pinhole", np.array([[*coefficients, 0.0]])  # k1, k2, r1, r2, k3 = 0
        else:
            raise RovlibError(f"calibration file {path}: {name} has distortion_model "
                              f"{distortion!r}; rovlib reads radtan and equidistant")
        cameras.append((K, D, size, lens))
    if cameras[0][2] != cameras[1][2]:
        raise RovlibError(f"calibration file {path}: cam0 is {cameras[0][2]} and cam1 "
                          f"{cameras[1][2]}: rovlib's stereo needs one image size")
    if cameras[0][3] != cameras[1][3]:
        raise RovlibError(f"calibration file {path}: cam0 is pinhole-"
                          f"{_KALIBR[cameras[0][3]]} and cam1 pinhole-{_KALIBR[cameras[1][3]]}: "
                          f"rovlib needs one lens model for both cameras")
    transform = _matrix(path, "cam1.T_cn_cnm1", _key(path, data["cam1"], "cam1", "T_cn_cnm1"),
                        (4, 4))
    if not np.array_equal(transform[3], (0, 0, 0, 1)):
        raise RovlibError(f"calibration file {path}: cam1.T_cn_cnm1 is not a rigid transform "
                          f"(its last row must be [0, 0, 0, 1], got {transform[3].tolist()})")
    (K1, D1, size, model), (K2, D2, _, _) = cameras
    rig = {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": transform[:3, :3].copy(),
           "T": transform[:3, 3:4].copy()}
    checks.rig(f"calibration file {path}", size, model, **rig)
    return checks.rectification(f"calibration file {path}",
                                rectified(size, rms=math.nan, model=model, **rig))


_KALIBR = {"pinhole": "radtan", "fisheye": "equi"}
_ROS_MODELS = {"plumb_bob": "pinhole", "equidistant": "fisheye"}


def _ros_camera(path: Path) -> dict:
    if not path.is_file():
        raise RovlibError(f"ROS camera_info file {path} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RovlibError(f"ROS camera_info file {path} cannot be read as text: {error}") \
            from None
    return camera_info(path, _yaml(path, text))


def camera_info(path, data: dict) -> dict:
    """One camera of a ROS camera_info mapping ``data`` (the YAML form: image_width,
    image_height, distortion_model, and camera_matrix, distortion_coefficients,
    rectification_matrix, projection_matrix each with ``data``), checked, as the dict that
    ``camera_info_pair`` takes; ``path`` names the file (or bag topic) in errors."""
    model = _key(path, data, "the camera_info", "distortion_model")
    if not isinstance(model, str) or model not in _ROS_MODELS:  # a list would not even hash
        raise RovlibError(f"calibration file {path}: distortion_model {model!r}; rovlib reads "
                          f"plumb_bob (OpenCV's k1, k2, p1, p2, k3) and equidistant (k1..k4)")
    result = {"model": _ROS_MODELS[model], "size": _size(path, "image_width/image_height",
                            [_key(path, data, "the camera_info", "image_width"),
                             _key(path, data, "the camera_info", "image_height")])}
    for key, name, shape in (("K", "camera_matrix", (3, 3)),
                             ("R", "rectification_matrix", (3, 3)),
                             ("P", "projection_matrix", (3, 4))):
        entry = _key(path, data, "the camera_info", name)
        result[key] = _matrix(path, f"{name}.data", _key(path, entry, name, "data"), shape)
        _ros_shape(path, name, entry, shape)
    entry = _key(path, data, "the camera_info", "distortion_coefficients")
    result["D"] = _distortion(path, "distortion_coefficients.data",
                              _key(path, entry, "distortion_coefficients", "data"),
                              result["model"])
    _ros_shape(path, "distortion_coefficients", entry, result["D"].shape)
    where = f"calibration file {path}"
    checks.check_size(where, result["size"])
    checks.check_camera(where, "camera_matrix", result["K"], result["D"], result["size"])
    checks.check_rotation(where, "rectification_matrix", result["R"])
    return result


def _ros_shape(path, name, entry: dict, shape) -> None:
    """A camera_info matrix's ``rows`` and ``cols``, which ROS's parser requires, must be its
    data's shape: a file that disagrees with itself is damaged, whichever of the two is right."""
    written = (_key(path, entry, name, "rows"), _key(path, entry, name, "cols"))
    if not all(_numbers_only(v) for v in written) or tuple(written) != tuple(shape):
        raise RovlibError(f"calibration file {path}: {name} has rows and cols {written[0]!r} "
                          f"x {written[1]!r}, its data {shape[0]} x {shape[1]}")


def load_ros_pair(left: str | os.PathLike, right: str | os.PathLike):
    """The calibration held by a left and a right ROS camera_info file (module docstring)."""
    left, right = Path(left), Path(right)
    return camera_info_pair(_ros_camera(left), _ros_camera(right), left, right)


def camera_info_pair(first: dict, second: dict, left, right):
    """The calibration held by two cameras' ``camera_info`` dicts (module docstring), ``left``
    and ``right`` naming where they came from (files, bag topics) in errors."""
    if first["size"] != second["size"]:
        raise RovlibError(f"ROS camera_info files {left} and {right} have different image sizes")
    if first["model"] != second["model"]:
        raise RovlibError(f"ROS camera_info files {left} and {right} have different distortion "
                          f"models: rovlib needs one lens model for both cameras")
    P1, P2, R1, R2 = first["P"], second["P"], first["R"], second["R"]
    if P1[0, 3] != 0 or P1[1, 3] != 0:
        raise RovlibError(f"ROS camera_info file {left}: projection_matrix of the left camera "
                          f"must have P[0,3] = P[1,3] = 0 (the baseline is the right camera's)")
    f = P2[0, 0]
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    if not f > 0 or (P2[0, 3] == 0 and P2[1, 3] == 0):
        raise RovlibError(f"ROS camera_info file {right}: projection_matrix has no baseline "
                          f"(P[0,3] = -f b for the right camera of a stereo pair)")
    shift = np.array([[P2[0, 3] / f], [P2[1, 3] / f], [0.0]])
    R = R2.T @ R1
    T = R2.T @ shift
    t = shift[1, 0] if vertical else shift[0, 0]
    cx1, cy1, cx2, cy2 = P1[0, 2], P1[1, 2], P2[0, 2], P2[1, 2]
    Q = np.array([[1.0, 0.0, 0.0, -cx1], [0.0, 1.0, 0.0, -cy1], [0.0, 0.0, 0.0, P1[0, 0]],
                  [0.0, 0.0, -1.0 / t, ((cy1 - cy2) if vertical else (cx1 - cx2)) / t]])
    E, F = essential_and_fundamental(first["K"], second["K"], R, T)
    where = f"ROS camera_info files {left} and {right}"
    checks.check_baseline(where, "T", float(np.linalg.norm(T)))
    return checks.rectification(where, StereoCalibration(
        first["size"], first["K"], first["D"], second["K"], second["D"], R, T, E, F, R1, R2, P1,
        P2, Q, math.nan, first["model"]))


__all__ = ["ROS_NAMES", "camera_info", "camera_info_pair", "load", "load_ros_pair"]
