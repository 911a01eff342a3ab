"""Stereo datasets in the two layouts that visual-odometry tools read: KITTI's and EuRoC's (ASL).

``read("kitti:DIR")`` / ``read("euroc:DIR")`` (``rovlib odometry --dataset``) give a
``rovlib.recordings.sequences.StereoSequence``: the image pairs, the frame times, the rig and, where the
dataset has it, the left camera's true pose at every frame.

* **KITTI odometry** (Geiger, Lenz & Urtasun, CVPR 2012): a sequence folder with ``image_0/`` (left)
  and ``image_1/`` (right), the same file names in both, already undistorted and rectified;
  ``calib.txt``, lines ``P0: ...`` to ``P3: ...`` of twelve numbers, the 3 x 4 projections after
  rectification (P1 = [K | (−f b, 0, 0)] for the right grey camera), and ``Tr``; ``times.txt``,
  one time in seconds per frame; ``poses.txt`` (or ``../../poses/NN.txt`` of the full tree), if
  given, twelve numbers per frame, the 3 x 4 pose of the left camera in the first frame's left
  camera axes (world <- camera, OpenCV axes), which is the ground truth as it is.
* **EuRoC MAV** (Burri et al., IJRR 2016): ``mav0/cam0/`` and ``mav0/cam1/``, each with
  ``data.csv`` (``#timestamp [ns],filename``), ``data/`` and ``sensor.yaml`` (``T_BS``, the
  camera's pose in the body frame, ``resolution``, ``intrinsics`` fu fv cu cv,
  ``distortion_model`` radial-tangential (OpenCV's k1 k2 p1 p2) or equidistant). The rig is
  x_r = R x_l + T from T_C1C0 = T_BS1⁻¹ T_BS0, rectified as ``rovlib calibrate`` does
  (``rovlib.calibration.rectification.rectified``). ``mav0/state_groundtruth_estimate0/data.csv``, if there,
  gives the body's pose in the world (p_RS_R, q_RS w x y z; its own ``sensor.yaml`` T_BS, if
  any, places that estimate's frame S in the body), interpolated at each frame's stamp (linear
  in position, spherical in rotation) and carried to the left camera through T_BS0.

Frames are paired by stamp (EuRoC's cameras are triggered together; a frame without a partner is
skipped and counted) or by name (KITTI). Every malformed file is refused in one line naming the
file and the line (``RovlibError``). ``write_kitti`` and ``write_euroc`` write a stereo recording
in these layouts (how the tests make their datasets; also a way to give rovlib's recordings to
other tools).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from rovlib.calibration import formats as calibration_io
from rovlib.calibration.rectification import rectified
from rovlib.core.errors import RovlibError
from rovlib.core.images import read_gray
from rovlib.recordings.sequences import StereoSequence, pair_stamps

KINDS = ("kitti", "euroc")
MAX_SKEW_NS = 1_000_000  # EuRoC's cameras share a trigger: their stamps agree to the ns


def read(spec: str, max_skew_ns: int = MAX_SKEW_NS) -> StereoSequence:
    """The sequence named by ``spec``, ``kitti:DIR`` or ``euroc:DIR`` (module docstring)."""
    kind, _, folder = str(spec).partition(":")
    if kind not in KINDS or not folder:
        raise RovlibError(f"--dataset wants KIND:DIR with KIND one of {', '.join(KINDS)}, got "
                          f"{spec!r}")
    folder = Path(os.path.expanduser(folder))
    if not folder.is_dir():
        raise RovlibError(f"dataset folder {folder} does not exist")
    return kitti(folder) if kind == "kitti" else euroc(folder, max_skew_ns)


def _numbers(path: Path, number: int, text: str, count: int | None = None) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()], float)
    except ValueError:
        raise RovlibError(f"{path} line {number}: not numbers: {text.strip()[:40]!r}") from None
    if (count is not None and values.size != count) or not np.isfinite(values).all():
        raise RovlibError(f"{path} line {number}: {values.size} values, {count} finite numbers "
                          f"wanted")
    return values


def _lines(path: Path) -> list[tuple[int, str]]:
    if not path.is_file():
        raise RovlibError(f"{path} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RovlibError(f"{path} cannot be read as text: {error}") from None
    return [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]


def kitti_calibration(path: Path, image_size: tuple[int, int]):
    """The rig of a KITTI ``calib.txt``: the grey cameras' P0 (left) and P1 (right); the images
    are rectified already, so no distortion and R1 = R2 = I."""
    found = {}
    for number, line in _lines(path):
        name, colon, rest = line.partition(":")
        if not colon:
            raise RovlibError(f"{path} line {number}: not NAME: twelve numbers")
        found[name.strip()] = _numbers(path, number, rest, 12).reshape(3, 4)
    for name in ("P0", "P1"):
        if name not in found:
            raise RovlibError(f"{path} has no {name} (the {'left' if name == 'P0' else 'right'} "
                              f"grey camera's projection)")
    cameras = [{"model": "pinhole", "size": image_size, "K": found[n][:, :3].copy(),
                "D": np.zeros((1, 5)), "R": np.eye(3), "P": found[n]} for n in ("P0", "P1")]
    if not cameras[1]["P"][0, 3] < 0:
        raise RovlibError(f"{path}: P1[0,3] must be -f b < 0 (the right camera to the right)")
    return calibration_io.camera_info_pair(*cameras, f"{path} P0", f"{path} P1")


def _kitti_poses(path: Path, frames: int) -> list:
    poses = []
    for number, line in _lines(path):
        matrix = _numbers(path, number, line, 12).reshape(3, 4)
        poses.append((matrix[:, :3].copy(), matrix[:, 3].copy()))
    if len(poses) < frames:
        raise RovlibError(f"{path} has {len(poses)} poses for {frames} frames")
    return poses[:frames]


def kitti(folder: Path) -> StereoSequence:
    """A KITTI odometry sequence folder (module docstring)."""
    folder = Path(folder)
    sides = []
    for name in ("image_0", "image_1"):
        if not (folder / name).is_dir():
            raise RovlibError(f"KITTI folder {folder} has no {name}/ (left image_0, right "
                              f"image_1)")
        sides.append(sorted(p.name for p in (folder / name).iterdir()
                            if p.suffix.lower() in (".png", ".jpg")))
    if sides[0] != sides[1]:
        missing = sorted(set(sides[0]) ^ set(sides[1]))[0]
        raise RovlibError(f"KITTI folder {folder}: {missing} is in one of image_0/, image_1/ "
                          f"and not the other")
    if len(sides[0]) < 2:
        raise RovlibError(f"KITTI folder {folder} has {len(sides[0])} frames: odometry needs two")
    times = [_numbers(folder / "times.txt", n, line, 1)[0]
             for n, line in _lines(folder / "times.txt")]
    if len(times) < len(sides[0]):
        raise RovlibError(f"{folder / 'times.txt'} has {len(times)} times for {len(sides[0])} "
                          f"frames")
    stamps = np.round(np.array(times[:len(sides[0])]) * 1e9).astype(np.int64)
    first = read_gray(folder / "image_0" / sides[0][0])
    calibration = kitti_calibration(folder / "calib.txt", (first.shape[1], first.shape[0]))
    poses = None
    for candidate in (folder / "poses.txt", folder.parent.parent / "poses" / f"{folder.name}.txt"):
        if candidate.is_file():
            poses = _kitti_poses(candidate, len(stamps))
            break
    pairs = [(str(folder / "image_0" / n), str(folder / "image_1" / n)) for n in sides[0]]
    return StereoSequence(pairs, stamps, calibration, poses, 0, f"KITTI {folder}")


def _sensor(path: Path) -> dict:
    import yaml

    if not path.is_file():
        raise RovlibError(f"{path} does not exist")
    # EuRoC's files may open with OpenCV's "%YAML:1.0", which YAML 1.1 parsers refuse
    text = "\n".join(line for line in path.read_text().splitlines()
                     if not line.startswith("%YAML"))
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RovlibError(f"{path} is not YAML: {str(error).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise RovlibError(f"{path} is not a YAML mapping")
    return data


def _entry(path: Path, data: dict, key: str, size: int) -> np.ndarray:
    value = data.get(key)
    if isinstance(value, dict):
        value = value.get("data")
    try:
        array = np.asarray(value, float).ravel()
    except (TypeError, ValueError):
        raise RovlibError(f"{path}: {key} is not numbers") from None
    if array.size != size or not np.isfinite(array).all():
        raise RovlibError(f"{path}: {key} must be {size} finite numbers"
                          + (" (absent)" if value is None else f", got {array.size}"))
    return array


def _euroc_camera(path: Path):
    """(K, D, size, model, T_BS) of one camera's sensor.yaml."""
    data = _sensor(path)
    T_BS = _entry(path, data, "T_BS", 16).reshape(4, 4)
    fu, fv, cu, cv = _entry(path, data, "intrinsics", 4)
    width, height = _entry(path, data, "resolution", 2)
    if str(data.get("camera_model", "pinhole")) != "pinhole":
        raise RovlibError(f"{path}: camera_model {data.get('camera_model')!r}; rovlib reads "
                          f"pinhole cameras")
    model = str(data.get("distortion_model", ""))
    coefficients = _entry(path, data, "distortion_coefficients", 4)
    if model in ("radial-tangential", "radtan", "plumb_bob"):
        lens, D = "pinhole", np.array([[*coefficients, 0.0]])
    elif model in ("equidistant", "equi", "fisheye"):
        lens, D = "fisheye", coefficients.reshape(1, 4)
    else:
        raise RovlibError(f"{path}: distortion_model {model!r}; rovlib reads radial-tangential "
                          f"and equidistant")
    K = np.array([[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])
    return K, D, (int(width), int(height)), lens, T_BS


def _euroc_frames(camera: Path) -> tuple[np.ndarray, list[str]]:
    path = camera / "data.csv"
    stamps, files = [], []
    for number, line in _lines(path):
        if line.lstrip().startswith("#"):
            continue
        stamp, _, name = line.partition(",")
        try:
            stamps.append(int(stamp))
        except ValueError:
            raise RovlibError(f"{path} line {number}: {stamp!r} is not a stamp in ns") from None
        files.append(str(camera / "data" / name.strip()))
    if np.any(np.diff(stamps) <= 0):
        raise RovlibError(f"{path}: the stamps must increase")
    return np.array(stamps, np.int64), files


def euroc_ground_truth(mav0: Path, stamps_ns, T_BS0) -> list | None:
    """The left camera's pose (R, p) at each stamp from state_groundtruth_estimate0 (module
    docstring), None where the stamp is outside it; None if the folder has none."""
    folder = mav0 / "state_groundtruth_estimate0"
    path = folder / "data.csv"
    if not path.is_file():
        return None
    rows = [(n, line) for n, line in _lines(path) if not line.lstrip().startswith("#")]
    if len(rows) < 2:
        raise RovlibError(f"{path} has {len(rows)} poses: at least two are needed")
    parsed = []
    for number, line in rows:
        fields = line.split(",")
        if len(fields) < 8:
            raise RovlibError(f"{path} line {number}: {len(fields)} fields, not timestamp, "
                              f"p x y z, q w x y z")
        parsed.append(_numbers(path, number, " ".join(fields[:8]), 8))
    values = np.array(parsed)
    try:
        times = np.array([int(line.split(",")[0]) for _, line in rows], np.int64)
    except ValueError:
        raise RovlibError(f"{path}: a timestamp is not a whole number of ns") from None
    if np.any(np.diff(times) <= 0):
        raise RovlibError(f"{path}: the stamps must increase")
    T_BS = np.eye(4)
    if (folder / "sensor.yaml").is_file():
        T_BS = _entry(folder / "sensor.yaml", _sensor(folder / "sensor.yaml"), "T_BS",
                      16).reshape(4, 4)
    rotations = Rotation.from_quat(values[:, [5, 6, 7, 4]])  # w x y z -> scipy's x y z w
    slerp = Slerp(times.astype(float), rotations)
    to_camera = np.linalg.inv(T_BS) @ T_BS0  # the left camera in the estimate's frame S
    poses = []
    for stamp in np.asarray(stamps_ns, np.int64):
        if not times[0] <= stamp <= times[-1]:
            poses.append(None)
            continue
        R_ws = slerp([float(stamp)]).as_matrix()[0]
        p_ws = np.array([np.interp(float(stamp), times.astype(float), values[:, c])
                         for c in (1, 2, 3)])
        poses.append((R_ws @ to_camera[:3, :3], R_ws @ to_camera[:3, 3] + p_ws))
    return poses


def euroc(folder: Path, max_skew_ns: int = MAX_SKEW_NS) -> StereoSequence:
    """An EuRoC (ASL) folder: the one holding ``mav0/``, or ``mav0/`` itself (module
    docstring)."""
    folder = Path(folder)
    mav0 = folder if folder.name == "mav0" else folder / "mav0"
    for name in ("cam0", "cam1"):
        if not (mav0 / name).is_dir():
            raise RovlibError(f"EuRoC folder {folder} has no mav0/{name}/")
    (K1, D1, size, model, T_BS0), (K2, D2, size2, model2, T_BS1) = \
        (_euroc_camera(mav0 / n / "sensor.yaml") for n in ("cam0", "cam1"))
    if size != size2 or model != model2:
        raise RovlibError(f"EuRoC folder {folder}: cam0 and cam1 differ in resolution or lens "
                          f"model: rovlib needs one of each for both")
    T_C1C0 = np.linalg.inv(T_BS1) @ T_BS0  # x_cam1 = R x_cam0 + T
    calibration = rectified(size, K1, D1, K2, D2, T_C1C0[:3, :3].copy(),
                            T_C1C0[:3, 3:4].copy(), model=model)
    (left_ns, left), (right_ns, right) = (_euroc_frames(mav0 / n) for n in ("cam0", "cam1"))
    matched, unpaired = pair_stamps(left_ns, right_ns, max_skew_ns)
    if len(matched) < 2:
        raise RovlibError(f"EuRoC folder {folder}: {len(matched)} stereo pairs within "
                          f"{max_skew_ns / 1e6:g} ms: odometry needs two")
    stamps = left_ns[[i for i, _ in matched]]
    pairs = [(left[i], right[j]) for i, j in matched]
    return StereoSequence(pairs, stamps, calibration, euroc_ground_truth(mav0, stamps, T_BS0),
                          unpaired, f"EuRoC {folder}")


def write_kitti(folder, pairs, stamps_ns, calibration, poses=None) -> Path:
    """A rectified stereo recording as a KITTI sequence folder: ``pairs`` of grey images
    rectified by ``calibration`` (rovlib's, R1 P1, R2 P2), times from ``stamps_ns``, and
    ``poses`` (R, p) of the left rectified camera in the first one's axes if given."""
    folder = Path(folder)
    rectifier = calibration.rectifier()
    for name in ("image_0", "image_1"):
        (folder / name).mkdir(parents=True, exist_ok=True)
    for k, (left, right) in enumerate(pairs):
        for name, image in zip(("image_0", "image_1"), rectifier.rectify(left, right)):
            if not cv2.imwrite(str(folder / name / f"{k:06d}.png"), image):
                raise RovlibError(f"could not write {folder / name / f'{k:06d}.png'}")
    stamps = np.asarray(stamps_ns, np.int64)
    (folder / "times.txt").write_text("".join(f"{(s - stamps[0]) / 1e9:.6e}\n" for s in stamps))
    lines = [f"P{i}: " + " ".join(f"{v:.12e}" for v in P.ravel()) for i, P in
             enumerate((calibration.P1, calibration.P2, calibration.P1, calibration.P2))]
    (folder / "calib.txt").write_text("\n".join(lines) + "\n")
    if poses is not None:
        (folder / "poses.txt").write_text("".join(
            " ".join(f"{v:.12e}" for v in np.column_stack([R, p]).ravel()) + "\n"
            for R, p in poses))
    return folder


def _listed(values) -> str:
    return ", ".join(repr(float(v)) for v in np.ravel(values))


_FOCI = ((0, 0), (1, 1), (0, 2), (1, 2))  # fu, fv, cu, cv in K


def write_euroc(folder, pairs, stamps_ns, calibration, T_BS0=np.eye(4), body_poses=None) -> Path:
    """A stereo recording (raw pairs of ``calibration``'s rig, a pinhole radial-tangential one
    with k3 = 0) as an EuRoC folder ``folder/mav0``: cam0 placed in the body by ``T_BS0``, cam1
    through the rig's R, T; ``body_poses`` (stamp ns, R, p) of the body in the world as its
    ground truth, if given."""
    mav0 = Path(folder) / "mav0"
    T_C1C0 = np.eye(4)
    T_C1C0[:3, :3], T_C1C0[:3, 3] = calibration.R, np.ravel(calibration.T)
    placements = (np.asarray(T_BS0, float), np.asarray(T_BS0, float) @ np.linalg.inv(T_C1C0))
    for side, (K, D, T_BS) in enumerate(((calibration.K1, calibration.D1, placements[0]),
                                         (calibration.K2, calibration.D2, placements[1]))):
        camera = mav0 / f"cam{side}"
        (camera / "data").mkdir(parents=True, exist_ok=True)
        D = np.ravel(D)
        rows = ["#timestamp [ns],filename"]
        for stamp, pair in zip(np.asarray(stamps_ns, np.int64), pairs):
            if not cv2.imwrite(str(camera / "data" / f"{stamp}.png"), pair[side]):
                raise RovlibError(f"could not write {camera / 'data' / f'{stamp}.png'}")
            rows.append(f"{stamp},{stamp}.png")
        (camera / "data.csv").write_text("\n".join(rows) + "\n")
        (camera / "sensor.yaml").write_text(
            "sensor_type: camera\n"
            f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{_listed(T_BS)}]\n"
            f"rate_hz: 20\nresolution: [{int(calibration.image_size[0])}, "
            f"{int(calibration.image_size[1])}]\ncamera_model: pinhole\n"
            f"intrinsics: [{', '.join(repr(float(K[i, j])) for i, j in _FOCI)}]\n"
            f"distortion_model: radial-tangential\n"
            f"distortion_coefficients: [{_listed(D[:4])}]\n")
    if body_poses is not None:
        truth = mav0 / "state_groundtruth_estimate0"
        truth.mkdir(parents=True, exist_ok=True)
        with open(truth / "data.csv", "w", newline="") as file:
            writer = csv.writer(file)
            writer.writerow(["#timestamp", "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]",
                             "q_RS_w []", "q_RS_x []", "q_RS_y []", "q_RS_z []"])
            for stamp, R, p in body_poses:
                x, y, z, w = Rotation.from_matrix(R).as_quat()
                writer.writerow([int(stamp), *(repr(float(v)) for v in (*p, w, x, y, z))])
    return mav0


__all__ = ["KINDS", "euroc", "euroc_ground_truth", "kitti", "kitti_calibration", "read",
           "write_euroc", "write_kitti"]
