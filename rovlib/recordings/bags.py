"""Stereo pairs out of ROS bags, with no ROS installed: ROS 1 ``.bag`` files and ROS 2 bag folders
(sqlite3 or mcap storage), read with ``rosbags`` (Ternaris, pure Python, Apache-2.0).

``read(path, left_topic, right_topic)`` (``rovlib odometry --bag``) gives a
``rovlib.recordings.sequences.StereoSequence``:

* images: ``sensor_msgs/Image`` in ``mono8``, ``rgb8``, ``bgr8`` (and ``rgba8``/``bgra8``), made
  grey as OpenCV does, or ``sensor_msgs/CompressedImage`` (any format ``cv2.imdecode`` reads,
  decoded straight to grey). A message that does not decode becomes an empty image: the pipeline
  reports that frame invalid, and the filters predict across it;
* times: each message's header stamp (the camera's), or its recording time where the driver left
  the stamp at zero. Left and right are paired by stamp (``rovlib.recordings.sequences.pair_stamps``,
  within ``max_skew_s``); a frame without a partner is skipped and counted;
* the rig: with no ``--calib``, from the ``camera_info`` topics beside the image topics (for
  ``/cam0/image_raw`` or ``/cam0/image_raw/compressed``, ``/cam0/camera_info``), their first
  messages read as a ROS camera_info pair (``rovlib.calibration.formats.camera_info_pair``: the
  rectification kept as the driver's calibration wrote it).

The images are read in a second pass over the bag as the odometry asks for them, so a long bag
is never held in memory. ``write`` makes a bag of a stereo recording in any of the three formats
(the tests' bags; also a way to hand rovlib's recordings to ROS tools).
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from rovlib.calibration import formats as calibration_io
from rovlib.core.errors import RovlibError
from rovlib.recordings.sequences import StereoSequence, pair_stamps

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
MAX_SKEW_S = 0.005  # two untriggered cameras at 30 frames/s are up to 17 ms apart: pass more
STORAGES = ("ros1", "sqlite3", "mcap")
_GREY = {"mono8": None, "8UC1": None, "rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY,
         "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}
_CHANNELS = {"mono8": 1, "8UC1": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}


def info_topic(image_topic: str) -> str:
    """The camera_info topic beside an image topic (ROS's image_transport convention)."""
    base = image_topic.removesuffix("/compressed").rstrip("/")
    return f"{base.rpartition('/')[0]}/camera_info"


@contextmanager
def _reader(path: Path):
    """The bag opened with rosbags' AnyReader; its failures to open as one line."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    if not path.exists():
        raise RovlibError(f"bag {path} does not exist")
    try:
        reader = AnyReader([path])
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise RovlibError(f"cannot read bag {path}: {first}") from None
    try:
        yield reader
    finally:
        reader.close()


def _stamp(message, recorded: int) -> int:
    stamp = message.header.stamp
    value = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return value if value > 0 else int(recorded)


def grey(message, msgtype: str) -> np.ndarray:
    """The 8-bit grey image of an Image or CompressedImage message; an empty array if it does
    not decode."""
    if msgtype == COMPRESSED:
        image = cv2.imdecode(np.frombuffer(bytes(message.data), np.uint8), cv2.IMREAD_GRAYSCALE)
        return image if image is not None else np.zeros((0, 0), np.uint8)
    channels = _CHANNELS[message.encoding]
    width, height, step = int(message.width), int(message.height), int(message.step)
    data = np.frombuffer(bytes(message.data), np.uint8)
    if step < width * channels or data.size < step * height:
        return np.zeros((0, 0), np.uint8)
    image = data[:step * height].reshape(height, step)[:, :width * channels]
    image = image.reshape(height, width, channels) if channels > 1 else image
    code = _GREY[message.encoding]
    return np.ascontiguousarray(image) if code is None else cv2.cvtColor(image, code)


class _Pairs:
    """The bag's matched pairs as (left, right) grey arrays, in time order, read as iterated."""

    def __init__(self, path: Path, topics: tuple[str, str], indices: list[tuple[int, int]]):
        self.path, self.topics, self.indices = path, topics, indices

    def __len__(self) -> int:
        return len(self.indices)

    def __iter__(self):
        wanted = [{i: n for n, i in enumerate(side)} for side in zip(*self.indices)]
        ready, next_pair = {}, 0
        with _reader(self.path) as reader:
            connections = [c for c in reader.connections if c.topic in self.topics]
            seen = [-1, -1]
            for connection, _, raw in reader.messages(connections=connections):
                side = self.topics.index(connection.topic)
                seen[side] += 1
                pair = wanted[side].get(seen[side])
                if pair is None:
                    continue  # a frame without a partner
                message = reader.deserialize(raw, connection.msgtype)
                ready.setdefault(pair, [None, None])[side] = grey(message, connection.msgtype)
                while next_pair in ready and all(v is not None for v in ready[next_pair]):
                    yield tuple(ready.pop(next_pair))
                    next_pair += 1


def read(path: str | os.PathLike, left_topic: str, right_topic: str, calibration=None,
         max_skew_s: float = MAX_SKEW_S) -> StereoSequence:
    """The stereo sequence on two image topics of a bag (module docstring); ``calibration``
    (a ``StereoCalibration``) instead of the bag's camera_info."""
    path = Path(os.path.expanduser(str(path)))
    topics = (left_topic, right_topic)
    if left_topic == right_topic:
        raise RovlibError(f"--left-topic and --right-topic are both {left_topic}")
    with _reader(path) as reader:
        kinds = {c.topic: c.msgtype for c in reader.connections}
        images = sorted(t for t, kind in kinds.items() if kind in (IMAGE, COMPRESSED))
        for side, topic in zip(("left", "right"), topics):
            if topic not in kinds:
                raise RovlibError(f"bag {path} has no topic {topic} ({side}); its image topics: "
                                  f"{', '.join(images) or 'none'}")
            if kinds[topic] not in (IMAGE, COMPRESSED):
                raise RovlibError(f"bag {path}: topic {topic} is {kinds[topic]}, not an image")
        wanted = [c for c in reader.connections if c.topic in topics]
        stamps = ([], [])
        for connection, recorded, raw in reader.messages(connections=wanted):
            message = reader.deserialize(raw, connection.msgtype)
            if connection.msgtype == IMAGE and message.encoding not in _GREY:
                raise RovlibError(f"bag {path}: topic {connection.topic} has encoding "
                                  f"{message.encoding!r}; rovlib reads "
                                  f"{', '.join(_GREY)} and compressed images")
            stamps[topics.index(connection.topic)].append(_stamp(message, recorded))
        for side, topic in enumerate(topics):
            if np.any(np.diff(stamps[side]) <= 0):
                k = int(np.flatnonzero(np.diff(stamps[side]) <= 0)[0]) + 1
                raise RovlibError(f"bag {path}: topic {topic}'s stamps do not increase (message "
                                  f"{k} is not after message {k - 1})")
        if calibration is None:
            calibration = _camera_info(reader, path, topics, kinds)
    matched, unpaired = pair_stamps(*stamps, int(round(max_skew_s * 1e9)))
    if len(matched) < 2:
        raise RovlibError(f"bag {path}: {len(matched)} stereo pairs on {left_topic} and "
                          f"{right_topic} within {max_skew_s * 1e3:g} ms: odometry needs two")
    pair_stamps_ns = np.array([stamps[0][i] for i, _ in matched], np.int64)
    return StereoSequence(_Pairs(path, topics, matched), pair_stamps_ns, calibration, None,
                          unpaired, f"bag {path} ({left_topic}, {right_topic})")


def _camera_info(reader, path: Path, topics, kinds):
    names = [info_topic(t) for t in topics]
    for name, topic in zip(names, topics):
        if kinds.get(name) != CAMERA_INFO:
            raise RovlibError(f"bag {path} has no {name} beside {topic}: give the rig's --calib")
    found = {}
    connections = [c for c in reader.connections if c.topic in names]
    for connection, _, raw in reader.messages(connections=connections):
        if connection.topic not in found:
            found[connection.topic] = _info_dict(reader.deserialize(raw, connection.msgtype))
        if len(found) == 2:
            break
    cameras = [calibration_io.camera_info(f"bag {path} topic {n}", found[n]) for n in names]
    return calibration_io.camera_info_pair(*cameras, f"{path}:{names[0]}", f"{path}:{names[1]}")


def _field(message, name: str):
    """A CameraInfo array: ROS 2 spells them k, d, r, p, ROS 1 K, D, R, P."""
    value = getattr(message, name, None)
    return np.asarray(value if value is not None else getattr(message, name.upper()), float)


def _info_dict(message) -> dict:
    """A CameraInfo message in the camera_info YAML form ``calibration_io.camera_info`` reads,
    with each matrix's rows and cols as the message defines them (K and R 3 x 3, D 1 x n, P
    3 x 4)."""
    def matrix(name, rows, cols=None):
        data = _field(message, name)
        return {"rows": rows, "cols": cols if cols is not None else len(data),
                "data": data.tolist()}

    return {"image_width": int(message.width), "image_height": int(message.height),
            "distortion_model": str(message.distortion_model),
            "camera_matrix": matrix("k", 3, 3), "distortion_coefficients": matrix("d", 1),
            "rectification_matrix": matrix("r", 3, 3), "projection_matrix": matrix("p", 3, 4)}


def write(path: str | os.PathLike, pairs, stamps_ns, calibration=None,
          topics=("/stereo/left/image_raw", "/stereo/right/image_raw"), encoding="mono8",
          storage: str = "ros1") -> Path:
    """A bag of grey stereo ``pairs`` stamped ``stamps_ns``: ``storage`` ros1 (a .bag file),
    sqlite3 or mcap (ROS 2 folders); ``encoding`` mono8, rgb8, bgr8 or ``png`` (a
    CompressedImage, lossless); with ``calibration``, a camera_info message on each side's
    camera_info topic with every frame, as camera drivers publish it."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    if storage not in STORAGES:
        raise RovlibError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    path = Path(path)
    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = store.types
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    kind = COMPRESSED if encoding == "png" else IMAGE
    writer = Writer1(path) if ros1 else Writer2(path, version=9, storage_plugin={
        "sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage])
    cameras = [] if calibration is None else \
        [_info_message(types, calibration, side, ros1) for side in (0, 1)]
    with writer:
        image_connections = [writer.add_connection(t, kind, typestore=store) for t in topics]
        info_connections = [writer.add_connection(info_topic(t), CAMERA_INFO, typestore=store)
                            for t in topics] if cameras else []
        for stamp, pair in zip(np.asarray(stamps_ns, np.int64), pairs):
            header = _header(types, int(stamp), ros1)
            for side, image in enumerate(pair):
                message = _image_message(types, header, image, encoding)
                writer.write(image_connections[side], int(stamp), serialize(message, kind))
                if cameras:
                    cameras[side].header = header
                    writer.write(info_connections[side], int(stamp),
                                 serialize(cameras[side], CAMERA_INFO))
    return path


def _header(types, stamp: int, ros1: bool):
    time = types["builtin_interfaces/msg/Time"](sec=stamp // 1_000_000_000,
                                                 nanosec=stamp % 1_000_000_000)
    extra = {"seq": 0} if ros1 else {}
    return types["std_msgs/msg/Header"](stamp=time, frame_id="camera", **extra)


def _image_message(types, header, image: np.ndarray, encoding: str):
    if encoding == "png":
        ok, data = cv2.imencode(".png", image)
        if not ok:
            raise RovlibError("could not encode a frame as PNG")
        return types[COMPRESSED](header=header, format="mono8; png compressed",
                                 data=data.ravel())
    if encoding not in ("mono8", "rgb8", "bgr8"):
        raise RovlibError(f"encoding must be mono8, rgb8, bgr8 or png, got {encoding!r}")
    if encoding != "mono8":
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB if encoding == "rgb8" else
                             cv2.COLOR_GRAY2BGR)
    height, width = image.shape[:2]
    return types[IMAGE](header=header, height=height, width=width, encoding=encoding,
                        is_bigendian=0, step=image.strides[0],
                        data=np.ascontiguousarray(image).ravel())


def _info_message(types, calibration, side: int, ros1: bool):
    K, D = (calibration.K1, calibration.D1) if side == 0 else (calibration.K2, calibration.D2)
    R, P = (calibration.R1, calibration.P1) if side == 0 else (calibration.R2, calibration.P2)
    arrays = {"d": np.ravel(D), "k": np.ravel(K), "r": np.ravel(R), "p": np.ravel(P)}
    if ros1:
        arrays = {name.upper(): value for name, value in arrays.items()}
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)
    return types[CAMERA_INFO](
        header=_header(types, 0, ros1), height=int(calibration.image_size[1]),
        width=int(calibration.image_size[0]),
        distortion_model="equidistant" if calibration.model == "fisheye" else "plumb_bob",
        binning_x=0, binning_y=0, roi=roi, **{k: np.asarray(v, np.float64) for k, v in
                                              arrays.items()})


__all__ = ["CAMERA_INFO", "COMPRESSED", "IMAGE", "MAX_SKEW_S", "STORAGES", "grey",
           "info_topic", "read", "write"]
