"""A real rig's calibration (OpenCV's stereo sample, ``rovlib calibrate`` on
data/opencv_stereo_chessboard, tests/data/real_rig) in each of the four formats rovlib reads,
swept through every malformed variant of ``tests/malformed``: each is refused in one line naming
the file, or, if it is read, it is the rig itself (the same matrices, to the last digit). No
variant ends in another exception, and none is read as a different, impossible rig."""

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from malformed import variants
from rovlib.calibration import formats as calibration_io
from rovlib.cli import main
from rovlib.core.errors import RovlibError

SEEDS = Path(__file__).parent / "data" / "real_rig"
# What a rig is known without: the YAML header, the RMS, Kalibr's overlaps and topics, ROS's name.
OPTIONAL = re.compile(r"^\s*(%YAML|---|rms:|cam_overlaps:|rostopic:|camera_name:)")
MATRICES = ("K1", "D1", "K2", "D2", "R", "T", "E", "F", "R1", "R2", "P1", "P2", "Q")

# Impossible values, each a regular-expression substitution (tests/malformed.variants).
_FILESTORAGE = {
    "image width 99,999,999": r"^image_width: 640=>image_width: 99999999",
    "image width 0": r"^image_width: 640=>image_width: 0",
    "image height negative": r"^image_height: 480=>image_height: -480",
    "image width 640.5": r"^image_width: 640=>image_width: 640.5",
    "image 20000 x 20000": r"^image_width: 640\nimage_height: 480=>"
                           r"image_width: 20000\nimage_height: 20000",
    "focal length 0": r"(K1: .*\n(?:.*\n){3}   data: \[ )535.04182445663582=>\g<1>0.",
    "focal length negative": r"(K1: .*\n(?:.*\n){3}   data: \[ )535.04182445663582=>\g<1>-535.",
    "focal length 1e12": r"(K1: .*\n(?:.*\n){3}   data: \[ )535.04182445663582=>\g<1>1.e+12",
    "focal length NaN": r"(K1: .*\n(?:.*\n){3}   data: \[ )535.04182445663582=>\g<1>.Nan",
    "principal point 10 km away": r"(K1: .*\n(?:.*\n){3}   data: \[ [^,]*, 0\., )"
                                  r"342.76468926557897=>\g<1>1.e+7",
    "K's last row not 0 0 1": r"(K2: .*\n(?:.*\n){4}.*), 1\. \]=>\g<1>, 7. ]",
    "T in millimetres": r"(T: .*\n(?:.*\n){3}   data: \[ )-0.083299754327627679=>\g<1>-83.3",
    "zero baseline": r"(T: .*\n(?:.*\n){3}   data: )\[[^\]]*\]=>\g<1>[ 0., 0., 0. ]",
    "R not a rotation": r"(R: .*\n(?:.*\n){3}   data: \[ )0.99998928066416048=>\g<1>2.",
    "distortion 1e9": r"(D1: .*\n(?:.*\n){3}   data: \[ )-0.27650645983102573=>\g<1>1.e+9",
    "distortion infinite": r"(D2: .*\n(?:.*\n){3}   data: \[ )-0.29153284814845176=>\g<1>.Inf",
}
_KALIBR = {
    "resolution 99,999,999 wide": r"resolution: \[640, 480\]=>resolution: [99999999, 480]",
    "resolution 0": r"resolution: \[640, 480\]=>resolution: [0, 480]",
    "resolution fractional": r"resolution: \[640, 480\]=>resolution: [640.5, 480]",
    "fu 0": r"intrinsics: \[535.0418244566358=>intrinsics: [0.0",
    "fu 1e12": r"intrinsics: \[535.0418244566358=>intrinsics: [1.0e+12",
    "fv NaN": r"(intrinsics: \[[^,]*, )534.9721049223964=>\g<1>.nan",
    "T_cn_cnm1 in millimetres": r"-0.08329975432762768=>-83.29975432762768",
    "T_cn_cnm1 zero translation": r"-0.08329975432762768\]=>0.0]",
    "T_cn_cnm1's last row not 0 0 0 1": r"- \[0.0, 0.0, 0.0, 1.0\]=>- [0.0, 0.0, 0.5, 1.0]",
    "T_cn_cnm1 not a rotation": r"- \[0.9999892806641605=>- [1.9999892806641605",
    "distortion 1e9": r"distortion_coeffs: \[-0.27650645983102573=>distortion_coeffs: [1.0e+9",
    "resolution a string": r"resolution: \[640, 480\]=>resolution: 640x480",
}
_ROS = {
    "image_width 99,999,999": r"^image_width: 640=>image_width: 99999999",
    "image_height 0": r"^image_height: 480=>image_height: 0",
    "camera_matrix fx 0": r"(camera_matrix:\n.*\n.*\n  data: \[)[^,]*=>\g<1>0.0",
    "projection f NaN": r"(projection_matrix:\n.*\n.*\n  data: \[)[^,]*=>\g<1>.nan",
    "baseline in millimetres": r"(projection_matrix:\n.*\n.*\n  data: \[(?:[^,]*, ){3})"
                               r"[^,]*=>\g<1>-43170.0",
    "rectification not a rotation": r"(rectification_matrix:\n.*\n.*\n  data: \[)[^,]*=>"
                                    r"\g<1>3.0",
    "distortion 1e9": r"(distortion_coefficients:\n.*\n.*\n  data: \[)[^,]*=>\g<1>1.0e+9",
}


def cases(tmp: Path):
    """``(label, path to load, the file that was spoiled)`` for every variant of every format."""
    for name, absurd in (("rovlib.yaml", _FILESTORAGE), ("minimal.yaml", _FILESTORAGE),
                         ("camchain.yaml", _KALIBR)):
        for index, (label, data) in enumerate(variants((SEEDS / name).read_text(), absurd)):
            path = tmp / f"{Path(name).stem}-{index}.yaml"
            path.write_bytes(data)
            yield f"{name}: {label}", path, path
    for side in ("left.yaml", "right.yaml"):
        other = ({"left.yaml", "right.yaml"} - {side}).pop()
        for index, (label, data) in enumerate(variants((SEEDS / "ros" / side).read_text(),
                                                       _ROS)):
            folder = tmp / f"ros-{Path(side).stem}-{index}"
            folder.mkdir()
            shutil.copy(SEEDS / "ros" / other, folder / other)
            (folder / side).write_bytes(data)
            yield f"ros/{side}: {label}", folder, folder / side


def outcome(path: Path):
    """``("refused", message)``, ``("accepted", calibration)`` or ``("traceback", error)``."""
    try:
        return "accepted", calibration_io.load(path)
    except RovlibError as error:
        return "refused", str(error)
    except Exception as error:  # what the sweep is for: any other exception is a bug
        return "traceback", f"{type(error).__name__}: {error}"


def same_rig(loaded, seed) -> bool:
    return loaded.image_size == seed.image_size and loaded.model == seed.model and all(
        np.array_equal(np.asarray(getattr(loaded, m)), np.asarray(getattr(seed, m)))
        for m in MATRICES)


def sweep(tmp: Path) -> dict[str, list[str]]:
    """Each case's label under its outcome: refused (one line naming the file), the seed rig
    read back, or wrong (a traceback, a message not naming the file, a different rig)."""
    seeds = {"rovlib.yaml": SEEDS / "rovlib.yaml", "minimal.yaml": SEEDS / "minimal.yaml",
             "camchain.yaml": SEEDS / "camchain.yaml", "ros": SEEDS / "ros"}
    seeds = {name: calibration_io.load(path) for name, path in seeds.items()}
    found = {"refused": [], "the rig": [], "traceback": [], "bad message": [], "wrong rig": []}
    for label, path, spoiled in cases(tmp):
        kind, result = outcome(path)
        if kind == "accepted":
            seed = seeds[label.split(":")[0].split("/")[0]]
            kind = "the rig" if same_rig(result, seed) else "wrong rig"
        elif kind == "refused" and ("\n" in result or str(spoiled.parent) not in result):
            kind = "bad message"
        found[kind].append(f"{label}: {result}" if kind != "the rig" else label)
    return found


def test_the_seeds_are_the_real_rig():
    seed = calibration_io.load(SEEDS / "rovlib.yaml")
    assert seed.image_size == (640, 480) and 0.083 < seed.baseline < 0.084
    for name in ("minimal.yaml", "ros"):
        other = calibration_io.load(SEEDS / name)
        assert np.allclose(other.P2, seed.P2, atol=1e-9) and np.allclose(other.Q, seed.Q)
    kalibr = calibration_io.load(SEEDS / "camchain.yaml")  # radtan: k3 = 0, so close only
    assert np.allclose(kalibr.T, seed.T) and abs(kalibr.P1[0, 0] / seed.P1[0, 0] - 1) < 0.05


@pytest.mark.slow
def test_every_malformed_calibration_is_refused_in_one_line_or_is_the_rig(tmp_path):
    found = sweep(tmp_path)
    total = sum(len(v) for v in found.values())
    assert total >= 400, total
    for kind in ("traceback", "bad message", "wrong rig"):
        assert not found[kind], f"{len(found[kind])} of {total} cases: {kind}:\n" + \
            "\n".join(found[kind][:20])
    # the rig is read back only where what was changed is not needed to know it
    for label in found["the rig"]:
        name, what = label.split(": ", 1)
        lines = (SEEDS / name).read_text().splitlines()
        number = re.match(r"line (\d+)", what)
        line = lines[int(number.group(1)) - 1] if number else lines[-1]  # or: last byte cut
        assert OPTIONAL.match(line), (label, line)
    assert len(found["refused"]) > 20 * len(found["the rig"]) > 0


def test_an_absurd_image_size_is_refused_before_anything_is_allocated(tmp_path, capsys):
    calib = tmp_path / "wide.yaml"
    calib.write_text((SEEDS / "rovlib.yaml").read_text().replace("image_width: 640",
                                                                 "image_width: 99999999"))
    out = tmp_path / "out.csv"
    code = main(["odometry", "--left", str(SEEDS / "none-*.png"), "--right",
                 str(SEEDS / "none-*.png"), "--calib", str(calib), "--out", str(out)])
    error = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert error.count("\n") == 1 and str(calib) in error and "99999999" in error


@pytest.mark.parametrize("key", ["cam0", "cam1"])
def test_a_kalibr_camchain_without_a_camera_line_is_refused(tmp_path, key):
    text = (SEEDS / "camchain.yaml").read_text()
    spoiled = tmp_path / "camchain.yaml"
    spoiled.write_text(text.replace(f"{key}:\n", ""))
    with pytest.raises(RovlibError, match="camchain.yaml"):
        calibration_io.load(spoiled)
