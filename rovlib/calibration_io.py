"""A rig's calibration from the files people have: one loader, each format detected.

``load(path)`` (what ``StereoCalibration.load`` and every ``--calib`` call) reads

- **rovlib's own file** (``rovlib calibrate``): OpenCV FileStorage with ``K1 D1 K2 D2 R T E F R1
  R2 P1 P2 Q``, image_width, image_height, rms and, for a fisheye rig only, ``model: fisheye``
  (absent: pinhole, so every older file reads as before);
- **a minimal OpenCV FileStorage file**, what anyone's ``cv2.stereoCalibrate`` gives: the image
  size (image_width and image_height, or image_size / imageSize as [w, h]) and K1 D1 K2 D2 R T
  (M1, M2 accepted for K1, K2, as OpenCV's stereo_calib sample names them). The rest is computed
  exactly as ``rovlib calibrate`` does (``rovlib.calibration.rectified``: Bouguet's
  ``cv2.stereoRectify`` with CALIB_ZERO_DISPARITY and alpha = 0; E = [T]× R, F = K2⁻ᵀ E K1⁻¹); the
  RMS is unknown (NaN). ``model: fisheye`` there means D1, D2 are ``cv2.fisheye``'s k1..k4;
- **Kalibr's camchain.yaml** (``cam0``, ``cam1``): ``intrinsics`` [fu, fv, pu, pv],
  ``resolution`` [w, h], ``distortion_coeffs``, and cam1's ``T_cn_cnm1``, the 4 × 4 transform from
  cam0's frame to cam1's, which is rovlib's x_r = R x_l + T (docs/design.md, § Frames). The
  ``pinhole-radtan`` model is OpenCV's with k3 = 0: D = (k1, k2, r1, r2, 0), a ``pinhole`` rig.
  ``pinhole-equi`` (Kannala–Brandt) is OpenCV's ``cv2.fisheye`` model with the same four
  coefficients: D = (k1, k2, k3, k4), a ``fisheye`` rig, rectified by ``cv2.fisheye``
  (``rovlib.calibration.rectified``). Both cameras must share one model; other camera models
  (omni, ds, eucm) and distortions (fov, none) are refused, named;
- **a pair of ROS camera_info files** (what ``rovlib calibrate --ros DIR`` writes): a folder with
  ``left.yaml`` and ``right.yaml``, each with ``camera_matrix``, ``distortion_model`` plumb_bob
  (pinhole) or equidistant (fisheye, k1..k4, as ROS's image_geometry reads it),
  ``distortion_coefficients``, ``rectification_matrix`` and ``projection_matrix``. The files
  hold the rectification itself (R1, R2, P1, P2), so it is kept as written; the rig follows from
  it: x_r = R2ᵀ (R1 x_l + t′) with t′ = (P2[0,3], P2[1,3], 0) / f, so R = R2ᵀ R1 and T = R2ᵀ t′,
  and Q is OpenCV's for that rectification.

A missing or malformed key is named in the error (``RovlibError``), with the file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from rovlib.errors import RovlibError

ROS_NAMES = ("left.yaml", "right.yaml")


def load(path: str | os.PathLike):
    """The ``rovlib.calibration.StereoCalibration`` in ``path``: a file in one of the formats of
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
    RovlibError naming ``name`` in ``path``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RovlibError(f"calibration file {path}: {name} is not numbers") from None
    if array.size != int(np.prod(shape)) or not np.all(np.isfinite(array)):
        raise RovlibError(f"calibration file {path}: {name} must be {' x '.join(map(str, shape))} "
                          f"finite numbers, got {array.size}")
    return array.reshape(shape)


def _size(path, name, value) -> tuple[int, int]:
    size = _matrix(path, name, value, (2,))
    if not (size > 0).all() or not np.all(size == np.round(size)):
        raise RovlibError(f"calibration file {path}: {name} must be two positive whole numbers")
    return int(size[0]), int(size[1])


def _load_filestorage(path: Path):
    from rovlib.calibration import _MATRICES, MODELS, StereoCalibration, rectified

    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        raise RovlibError(f"calibration file {path} is not OpenCV FileStorage YAML") from None
    try:
        def node(*names):
            for name in names:
                found = storage.getNode(name)
                if not found.empty():
                    return found
            return None

        values = {}
        for name in _MATRICES:
            found = node(name, {"K1": "M1", "K2": "M2"}.get(name, name))
            matrix = found.mat() if found is not None and found.isMap() else None
            if found is not None and matrix is None:
                raise RovlibError(f"calibration file {path}: {name} is not an OpenCV matrix")
            if matrix is not None:
                values[name] = matrix
        width, height = (node(k) for k in ("image_width", "image_height"))
        if width is not None and height is not None:
            size = (width.real(), height.real())
        else:
            found = node("image_size", "imageSize")
            size = found.mat() if found is not None and found.isMap() else \
                [found.at(i).real() for i in range(found.size())] if found is not None else None
        rms = node("rms")
        rms = rms.real() if rms is not None else math.nan
        found = node("model")
        model = "pinhole" if found is None else found.string() if found.isString() else None
    finally:
        storage.release()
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
    derived = [n for n in _MATRICES if n not in rig]
    if all(n in values for n in derived):  # rovlib's own file: kept as written
        for name in ("D1", "D2") if model == "fisheye" else ():
            _distortion(path, name, values[name], model)  # the file named in the error
        return StereoCalibration(image_size=size, rms=float(rms), model=model, **values)
    partial = [n for n in derived if n not in values]
    if len(partial) < len(derived):  # a rectification in part is a damaged file, not a minimal one
        raise RovlibError(f"calibration file {path} has no matrix {partial[0]!r} (it holds a "
                          f"rectification in part; a minimal file has only K1 D1 K2 D2 R T)")
    return rectified(size, _matrix(path, "K1", rig["K1"], (3, 3)),
                     _distortion(path, "D1", rig["D1"], model),
                     _matrix(path, "K2", rig["K2"], (3, 3)),
                     _distortion(path, "D2", rig["D2"], model),
                     _matrix(path, "R", rig["R"], (3, 3)),
                     _matrix(path, "T", rig["T"], (3, 1)), rms=float(rms), model=model)


def _distortion(path, name, value, model: str = "pinhole") -> np.ndarray:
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
    from rovlib.calibration import rectified

    cameras = []
    for name in ("cam0", "cam1"):
        camera = _key(path, data, "the camchain", name)
        model = str(camera.get("camera_model", "pinhole")) if isinstance(camera, dict) else ""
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
    (K1, D1, size, model), (K2, D2, _, _) = cameras
    return rectified(size, K1, D1, K2, D2, transform[:3, :3].copy(),
                     transform[:3, 3:4].copy(), rms=math.nan, model=model)


_KALIBR = {"pinhole": "radtan", "fisheye": "equi"}
_ROS_MODELS = {"plumb_bob": "pinhole", "equidistant": "fisheye"}


def _ros_camera(path: Path) -> dict:
    if not path.is_file():
        raise RovlibError(f"ROS camera_info file {path} does not exist")
    return camera_info(path, _yaml(path, path.read_text()))


def camera_info(path, data: dict) -> dict:
    """One camera of a ROS camera_info mapping ``data`` (the YAML form: image_width,
    image_height, distortion_model, and camera_matrix, distortion_coefficients,
    rectification_matrix, projection_matrix each with ``data``), checked, as the dict that
    ``camera_info_pair`` takes; ``path`` names the file (or bag topic) in errors."""
    model = _key(path, data, "the camera_info", "distortion_model")
    if model not in _ROS_MODELS:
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
    entry = _key(path, data, "the camera_info", "distortion_coefficients")
    result["D"] = _distortion(path, "distortion_coefficients.data",
                              _key(path, entry, "distortion_coefficients", "data"),
                              result["model"])
    return result


def load_ros_pair(left: str | os.PathLike, right: str | os.PathLike):
    """The calibration held by a left and a right ROS camera_info file (module docstring)."""
    left, right = Path(left), Path(right)
    return camera_info_pair(_ros_camera(left), _ros_camera(right), left, right)


def camera_info_pair(first: dict, second: dict, left, right):
    """The calibration held by two cameras' ``camera_info`` dicts (module docstring), ``left``
    and ``right`` naming where they came from (files, bag topics) in errors."""
    from rovlib.calibration import StereoCalibration, essential_and_fundamental

    if first["size"] != second["size"]:
        raise RovlibError(f"ROS camera_info files {left} and {right} have different image sizes")
    if first["model"] != second["model"]:
        raise RovlibError(f"ROS camera_info files {left} and {right} have different distortion "
                          f"models: rovlib needs one lens model for both cameras")
    P1, P2, R1, R2 = first["P"], second["P"], first["R"], second["R"]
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
    return StereoCalibration(first["size"], first["K"], first["D"], second["K"], second["D"], R, T,
                             E, F, R1, R2, P1, P2, Q, math.nan, first["model"])


__all__ = ["ROS_NAMES", "camera_info", "camera_info_pair", "load", "load_ros_pair"]
