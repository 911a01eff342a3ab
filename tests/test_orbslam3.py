"""The real ORB-SLAM3 as an external peer (docs/design.md, § Methods): vocabulary, settings, the
pipe, the estimates.

The vocabulary and settings tests check the files against the rules of ORB-SLAM3's own readers
(Thirdparty/DBoW2 ``TemplatedVocabulary::loadFromTextFile`` and ``transform``, FORB.cpp;
src/Settings.cc), transliterated here independently of the writer. The end-to-end tests fly a
short rendered survey through ORB-SLAM3 stereo and score it against truth.csv; they need the
peer's environment (``make peers``) and skip, saying why, without it.
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from rovlib.calibration import formats as calibration_io
from rovlib.methods import orbslam3
from rovlib.core.errors import RovlibError
from rovlib.core.images import read_gray
from rovlib.sim.camera import simulated_calibration
from rovlib.sim.recording import Frame, interval_twist, read_truth, simulate
from rovlib.control.missions import scenario
from rovlib.sim.vocabulary_frames import SEEDS, training_images
from rovlib.studies import cache

ROOT = Path(__file__).resolve().parents[1]
PEER_PYTHON, NO_PEER = orbslam3.peer_python()
needs_peer = pytest.mark.skipif(PEER_PYTHON is None, reason=NO_PEER or "peer available")


def load_builder():
    """peers/orbslam3/vocabulary.py (numpy + OpenCV only: it runs in either environment)."""
    if "peer_vocabulary" not in sys.modules:
        spec = importlib.util.spec_from_file_location("peer_vocabulary",
                                                      orbslam3.VOCABULARY_BUILDER)
        module = importlib.util.module_from_spec(spec)
        sys.modules["peer_vocabulary"] = module
        spec.loader.exec_module(module)
    return sys.modules["peer_vocabulary"]


def dbow2_load(text: str) -> dict:
    """What loadFromTextFile + transform make of ``text``, transliterated: ``std::getline`` until
    eof (so a final newline yields one more, empty, line), a node per line, ``m_nodes.reserve`` of
    (k^(L+1) - 1)/(k - 1) whose overflow reallocates and leaves ``m_words`` dangling, a node a leaf
    for ``transform`` when it has no children and a word when flagged so."""
    header, *lines = text.split("\n")
    k, L, scoring, weighting = (int(v) for v in header.split())
    assert 0 <= k <= 20 and 1 <= L <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3
    capacity = int((k ** (L + 1) - 1) / (k - 1))
    parents, flagged, children = [None], [False], {0: []}
    for nid, line in enumerate(lines, start=1):
        fields = line.split()
        assert len(fields) == 35, f"node {nid}: {len(fields)} fields (stringstream would read " \
                                  f"garbage for the missing ones)"
        pid = int(fields[0])
        assert 0 <= pid < nid, f"node {nid}: parent {pid} is not a node yet"
        assert all(0 <= int(v) <= 255 for v in fields[2:34])
        float(fields[34])
        parents.append(pid)
        flagged.append(int(fields[1]) > 0)
        children.setdefault(pid, []).append(nid)
        children[nid] = []
    assert len(parents) <= capacity, "m_nodes outgrew its reserve: word pointers dangle"
    for nid in range(1, len(parents)):
        leaf_for_transform = not children[nid]
        assert leaf_for_transform == flagged[nid], f"node {nid}: leaf flag {flagged[nid]} but " \
                                                   f"{len(children[nid])} children"
    assert children[0], "transform reads the root's first child"
    return {"k": k, "L": L, "nodes": len(parents), "words": sum(flagged)}


# --- vocabulary --------------------------------------------------------------------------------

def test_majority_centre_is_dbow2s_meanvalue():
    builder = load_builder()
    a = np.zeros(32, np.uint8)
    b = np.zeros(32, np.uint8)
    a[0], b[0], b[31] = 0b1000_0001, 0b0000_0011, 0b1000_0000
    bits = np.unpackbits(np.stack([a, b]), axis=1)
    # two members: N2 = 2/2 + 0 = 1, a bit set in either is set (FORB::meanValue)
    assert builder.majority(bits).tolist() == (a | b).tolist()
    c = np.zeros(32, np.uint8)
    bits3 = np.unpackbits(np.stack([a, b, c]), axis=1)
    # three: N2 = 1 + 1 = 2, only the bit both a and b have
    assert builder.majority(bits3).tolist() == (a & b).tolist()


def test_hamming_distance_is_the_popcount_of_xor():
    builder = load_builder()
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, (5, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (4, 32), dtype=np.uint8)
    expected = np.array([[np.unpackbits(x ^ y).sum() for y in b] for x in a])
    assert np.array_equal(builder.hamming(builder._words(a), builder._words(b)), expected)


def small_vocabulary(k=3, levels=3, seed=0):
    builder = load_builder()
    rng = np.random.default_rng(seed)
    centres = rng.integers(0, 256, (6, 32), dtype=np.uint8)
    documents = []
    for _ in range(8):  # descriptors scattered around a few centres, a few flipped bits each
        picks = centres[rng.integers(0, len(centres), 60)]
        flips = np.packbits(rng.random((60, 256)) < 0.05, axis=1)
        documents.append(picks ^ flips)
    params = builder.Params(k=k, levels=levels, seed=seed)
    return builder, documents, builder.build(documents, params)


def test_vocabulary_text_loads_by_dbow2s_rules_and_is_deterministic():
    builder, documents, vocabulary = small_vocabulary()
    text = builder.to_text(vocabulary)
    assert text.split("\n")[0] == "3 3 0 0"  # k L scoring (L1_NORM) weighting (TF_IDF)
    assert not text.endswith("\n")
    loaded = dbow2_load(text)
    assert loaded["nodes"] == len(vocabulary.parent) and loaded["words"] > 9
    assert builder.check_text(text)["nodes"] == loaded["nodes"]
    assert builder.to_text(small_vocabulary()[2]) == text  # seeded: the same bytes again
    assert builder.to_text(small_vocabulary(seed=1)[2]) != text


def test_word_weights_are_dbow2s_idf():
    builder, documents, vocabulary = small_vocabulary()
    words = [set(builder.transform(vocabulary, d).tolist()) for d in documents]
    leaves = np.flatnonzero(vocabulary.is_leaf)
    for leaf in leaves[:20]:
        n_i = sum(leaf in w for w in words)
        expected = np.log(len(documents) / n_i) if n_i else 0.0
        assert vocabulary.weight[leaf] == pytest.approx(expected)
    assert np.all(vocabulary.weight[~vocabulary.is_leaf] == 0)


def test_transform_descends_to_the_nearest_child_first_on_a_tie():
    builder, documents, vocabulary = small_vocabulary()
    children = {}
    for nid in range(1, len(vocabulary.parent)):
        children.setdefault(int(vocabulary.parent[nid]), []).append(nid)
    for descriptor in documents[0][:25]:  # DBoW2's loop, written out
        node = 0
        while children.get(node):
            distances = [int(np.unpackbits(descriptor ^ vocabulary.descriptors[c]).sum())
                         for c in children[node]]
            node = children[node][int(np.argmin(distances))]
        assert builder.transform(vocabulary, descriptor[None])[0] == node


@pytest.mark.parametrize("breakage, message", [
    (lambda t: t + "\n", "newline"),
    (lambda t: t.replace("3 3 0 0", "3 1 0 0", 1), "exceed"),
    (lambda t: t.replace("3 3 0 0", "30 3 0 0", 1), "ranges"),
    (lambda t: "\n".join(t.split("\n")[:1] + ["7 " + t.split("\n")[1].split(" ", 1)[1]]
                         + t.split("\n")[2:]), "earlier node"),
])
def test_check_text_refuses_what_the_loader_would_break_on(breakage, message):
    builder, _, vocabulary = small_vocabulary()
    broken = breakage(builder.to_text(vocabulary))
    with pytest.raises(ValueError, match=message):
        builder.check_text(broken)
    with pytest.raises(AssertionError):
        dbow2_load(broken)


def test_a_leaf_flag_on_an_inner_node_is_refused():
    builder, _, vocabulary = small_vocabulary()
    lines = builder.to_text(vocabulary).split("\n")
    first = lines[1].split(" ")  # node 1 has children (60+ descriptors per centre)
    assert first[1] == "0"
    lines[1] = " ".join([first[0], "1"] + first[2:])
    with pytest.raises(ValueError, match="flagged a leaf"):
        builder.check_text("\n".join(lines))


# --- settings ----------------------------------------------------------------------------------

REQUIRED = {  # src/Settings.cc: key -> what readParameter<> insists on
    "Camera.type": "string", "Camera1.fx": "real", "Camera1.fy": "real", "Camera1.cx": "real",
    "Camera1.cy": "real", "Camera2.fx": "real", "Camera2.fy": "real", "Camera2.cx": "real",
    "Camera2.cy": "real", "Stereo.T_c1_c2": "mat", "Stereo.ThDepth": "real",
    "Camera.height": "int", "Camera.width": "int", "Camera.fps": "int", "Camera.RGB": "int",
    "ORBextractor.nFeatures": "int", "ORBextractor.scaleFactor": "real",
    "ORBextractor.nLevels": "int", "ORBextractor.iniThFAST": "int",
    "ORBextractor.minThFAST": "int",
    **{f"Viewer.{key}": "real" for key in ("KeyFrameSize", "KeyFrameLineWidth", "GraphLineWidth",
                                            "PointSize", "CameraSize", "CameraLineWidth",
                                            "ViewpointX", "ViewpointY", "ViewpointZ",
                                            "ViewpointF")},
}


def read_settings(text: str):
    return cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)


@pytest.mark.parametrize("rectified", [True, False])
def test_settings_have_every_key_orbslam3_requires_with_its_type(rectified):
    storage = read_settings(orbslam3.settings_text(simulated_calibration(), rectified=rectified))
    assert storage.getNode("File.version").string() == "1.0"
    assert storage.getNode("Camera.type").string() == "PinHole"
    for key, kind in REQUIRED.items():
        node = storage.getNode(key)
        assert not node.empty(), key
        if kind == "int":
            assert node.isInt(), key
        elif kind == "real":
            assert node.isReal() or node.isInt(), key
        elif kind == "string":
            assert node.isString(), key
        else:
            assert node.mat().shape == (4, 4), key
    assert storage.getNode("loopClosing").real() == 0  # the seabed repeats: no false loops
    assert storage.getNode("Camera.width").real() == 768
    assert storage.getNode("Camera.fps").real() == 5
    has_distortion = not storage.getNode("Camera1.k1").empty()
    assert has_distortion == (not rectified)


def test_raw_settings_give_camera2_in_camera1_the_inverse_of_rovlibs_R_T():
    c = simulated_calibration()
    storage = read_settings(orbslam3.settings_text(c, rectified=False))
    T_c1_c2 = storage.getNode("Stereo.T_c1_c2").mat()
    R, T = c.R, c.T.ravel()
    expected = np.eye(4)
    expected[:3, :3], expected[:3, 3] = R.T, -R.T @ T  # x_l = R^T x_r - R^T T
    assert np.allclose(T_c1_c2, expected, atol=1e-6)
    assert T_c1_c2[0, 3] == pytest.approx(0.1, rel=0.01)  # the right camera 0.1 m to the right
    for name, K, D in (("Camera1", c.K1, c.D1), ("Camera2", c.K2, c.D2)):
        assert storage.getNode(f"{name}.fx").real() == pytest.approx(K[0, 0])
        assert storage.getNode(f"{name}.cy").real() == pytest.approx(K[1, 2])
        assert storage.getNode(f"{name}.k1").real() == pytest.approx(D.ravel()[0])
        assert storage.getNode(f"{name}.k3").real() == pytest.approx(D.ravel()[4])


def test_rectified_settings_are_the_rectified_pair_a_baseline_apart():
    c = simulated_calibration()
    storage = read_settings(orbslam3.settings_text(c))
    T_c1_c2 = storage.getNode("Stereo.T_c1_c2").mat()
    baseline = -c.P2[0, 3] / c.P2[0, 0]
    assert np.allclose(T_c1_c2, [[1, 0, 0, baseline], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                       atol=1e-7)
    assert storage.getNode("Camera1.fx").real() == pytest.approx(c.P1[0, 0])
    assert storage.getNode("Camera2.cx").real() == pytest.approx(c.P2[0, 2])


def test_settings_from_a_calibration_file(tmp_path):
    path = tmp_path / "rig.yaml"
    simulated_calibration(baseline=0.3).save(path)
    text = orbslam3.settings_text(calibration_io.load(path), rate_hz=10)
    storage = read_settings(text)
    assert storage.getNode("Stereo.T_c1_c2").mat()[0, 3] == pytest.approx(0.3, rel=1e-3)
    assert storage.getNode("Camera.fps").real() == 10


# --- the twist from two poses ------------------------------------------------------------------

def test_twist_between_poses_is_truth_csvs_convention():
    rng = np.random.default_rng(5)
    for _ in range(5):
        R0 = cv2.Rodrigues(rng.normal(0, 1, 3))[0]
        R1 = R0 @ cv2.Rodrigues(rng.normal(0, 0.1, 3))[0]
        p0, p1 = rng.normal(0, 1, 3), rng.normal(0, 1, 3)
        first = Frame(0.0, None, None, None, R0, p0, 0.4)
        second = Frame(0.2, None, None, None, R1, p1, 0.4)
        pose_cw = [np.block([[R.T, (-R.T @ p).reshape(3, 1)], [np.zeros((1, 3)), 1]])
                   for R, p in ((R0, p0), (R1, p1))]
        assert np.allclose(orbslam3.twist_between(*pose_cw, 0.2), interval_twist(first, second))


def test_no_peer_interpreter_is_reported_not_raised(monkeypatch, tmp_path):
    monkeypatch.setenv("ROVLIB_PEER_PYTHON", str(tmp_path / "missing" / "python"))
    python, why = orbslam3.peer_python()
    assert python is None and "make peers" in why


# --- end to end, through the peer process ------------------------------------------------------

@pytest.fixture(scope="module")
def vocabulary():
    folder = ROOT / "build" / "peers"
    start = time.perf_counter()
    path = orbslam3.vocabulary(training_images(folder), folder)
    print(f"vocabulary {path.name} ready in {time.perf_counter() - start:.1f} s "
          f"(rendered frames from seeds {SEEDS})")
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return simulate(scenario("survey", speed=0.15), tmp_path_factory.mktemp("peer") / "survey",
                    duration=15.0, progress=False)


def pairs(folder: Path):
    return [(read_gray(left), read_gray(right)) for left, right in
            zip(sorted((folder / "left").glob("*.png")), sorted((folder / "right").glob("*.png")))]


@pytest.mark.slow
@needs_peer
def test_the_cached_vocabulary_loads_by_dbow2s_rules(vocabulary):
    text = vocabulary.read_text()
    loaded = dbow2_load(text)
    assert (loaded["k"], loaded["L"]) == (10, 5)
    assert 30_000 < loaded["nodes"] <= 111_111
    assert vocabulary.name.startswith("orbvoc-")


@pytest.mark.slow
@needs_peer
def test_orbslam3_stereo_measures_the_survey_against_truth(vocabulary, recording):
    calibration = calibration_io.load(recording / "calib.yaml")
    truth = read_truth(recording / "truth.csv")
    frames = pairs(recording)
    with orbslam3.OrbSlam3Stereo(calibration, vocabulary, rate_hz=5) as peer:
        estimates = [peer.process(left, right) for left, right in frames]
        lost = peer.lost_frames()
        cpu = np.nanmedian([f.cpu_ms for f in peer.frames])
        wall = np.median([f.wall_ms for f in peer.frames])
    assert not estimates[0].valid and "previous frame" in estimates[0].reason
    for e in estimates:  # invalid frames carry finite zeros, valid ones finite numbers
        assert np.all(np.isfinite(e.twist)) and np.isfinite(e.distance_m)
    # estimate k is the interval k-1 -> k, truth row k-1
    twist = np.array([e.twist for e in estimates[1:]])
    valid = np.array([e.valid for e in estimates[1:]])
    assert valid.mean() >= 0.9, [e.reason for e in estimates if not e.valid]
    assert lost <= 0.1 * len(frames)
    true = np.column_stack([truth[c] for c in "uvwpqr"])
    error = np.abs(twist - true)[valid]
    median, p90 = np.median(error, axis=0), np.percentile(error, 90, axis=0)
    # measured (15 s survey at 0.15 m/s, 76 frames, machine under load): median u 2.2, v (surge)
    # 2.5, w 0.6 mm/s, p 5.6, q 5.1, r 1.3 mrad/s; p90 v 9 mm/s. Tolerances about 3x those.
    assert median[1] < 0.008 and p90[1] < 0.027, (median, p90)
    assert median[0] < 0.007 and median[2] < 0.002 and median[5] < 0.004, median
    assert median[3] < 0.017 and median[4] < 0.016, median
    distance = np.array([e.distance_m for e in estimates])
    distance_valid = np.array([e.distance_valid for e in estimates])
    assert distance_valid.mean() >= 0.9
    n = len(truth["distance_m"])  # one row per interval: the last frame has none
    distance_error = np.abs(distance[:n] - truth["distance_m"])[distance_valid[:n]]
    # measured 0.17 mm median, 0.44 mm p90 (flat pool floor, 0.40-0.45 m)
    assert np.median(distance_error) < 0.0006 and np.percentile(distance_error, 90) < 0.0015
    print(f"ORB-SLAM3 stereo: surge error median {median[1] * 1e3:.1f} mm/s, p90 "
          f"{p90[1] * 1e3:.1f}; distance median {np.median(distance_error) * 1e3:.2f} mm; "
          f"{wall:.0f} ms wall, {cpu:.0f} ms CPU per frame")


@pytest.mark.slow
@needs_peer
@pytest.mark.parametrize("fault", ["kill", "hang"])
def test_a_peer_killed_or_hung_mid_run_gives_invalid_estimates_with_a_reason(
        vocabulary, recording, fault, tmp_path):
    calibration = calibration_io.load(recording / "calib.yaml")
    frames = pairs(recording)[:8]
    with orbslam3.OrbSlam3Stereo(calibration, vocabulary, timeout_s=3.0, workdir=tmp_path) as peer:
        before = [peer.process(left, right) for left, right in frames[:4]]
        assert before[-1].valid
        process = peer._process
        os.kill(process.pid, signal.SIGKILL if fault == "kill" else signal.SIGSTOP)
        start = time.perf_counter()
        after = [peer.process(left, right) for left, right in frames[4:]]
        elapsed = time.perf_counter() - start
    assert process.poll() is not None  # gone, not left behind
    assert elapsed < 3.0 + 10.0
    for e in after:
        assert not e.valid and not e.distance_valid
        assert np.all(e.twist == 0) and e.distance_m == 0
        assert "ORB-SLAM3 peer failed" in e.reason
    expected = "exited" if fault == "kill" else "did not answer"
    assert expected in after[0].reason and expected in after[-1].reason
    assert peer.lost_frames() == len(after)
    assert "Vocabulary loaded" in peer.log_path.read_text()  # ORB-SLAM3's own log, kept


def _exchange(process, request: dict, payload: bytes = b"") -> dict:
    process.stdin.write(json.dumps(request).encode() + b"\n" + payload)
    process.stdin.flush()
    return json.loads(process.stdout.readline())


@needs_peer
@pytest.mark.parametrize("mode", ["monocular", "imu_monocular"])
def test_the_protocol_checks_what_each_monocular_mode_is_fed(vocabulary, tmp_path, mode):
    from rovlib.methods.orbslam3_mono import ImuNoise, imu_settings_text

    calibration = simulated_calibration()
    text = orbslam3.settings_text(calibration)
    if mode == "imu_monocular":
        text += imu_settings_text(ImuNoise(1e-3, 1e-2, 1e-5, 1e-3, 100.0), np.eye(4))
    settings = tmp_path / "settings.yaml"
    settings.write_text(text)
    width, height = (int(v) for v in calibration.image_size)
    image = np.random.default_rng(0).integers(0, 255, (height, width), np.uint8).tobytes()
    frame = {"op": "track", "t": 0.0, "width": width, "height": height}
    process = subprocess.Popen([str(PEER_PYTHON), str(orbslam3.SERVER)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        replies = [_exchange(process, {"op": "init", "mode": "sonar"}),
                   _exchange(process, {"op": "dance"}),
                   _exchange(process, {"op": "init", "mode": mode, "vocabulary": str(vocabulary),
                                       "settings": str(settings)}),
                   _exchange(process, {**frame, "images": 2}, image + image),
                   _exchange(process, {**frame, "images": 1,
                                       **({"imu": [[0.0] * 7]} if mode == "monocular" else {})},
                             image),
                   _exchange(process, {**frame, "images": 1,
                                       **({"imu": [[0.0, 0, 0, 0, 0, 0, -9.81]]}
                                          if mode == "imu_monocular" else {})}, image),
                   _exchange(process, {"op": "shutdown"})]
        assert process.wait(timeout=30) == 0
    finally:
        if process.poll() is None:
            process.kill()
    assert not replies[0]["ok"] and "unknown mode" in replies[0]["error"]
    assert not replies[1]["ok"] and "unknown op" in replies[1]["error"]
    assert replies[2]["ok"] and replies[2]["mode"] == mode
    assert not replies[3]["ok"] and "takes 1 images" in replies[3]["error"]
    assert not replies[4]["ok"] and ("takes no IMU" in replies[4]["error"] or
                                     "needs the IMU samples" in replies[4]["error"])
    assert replies[5]["ok"] and replies[5]["pose_cw"] is None  # one frame: nothing to track yet
    assert replies[5]["state"] != "OK" and replies[5]["imu_initialized"] is False
    assert replies[6]["ok"]


@pytest.mark.slow
@needs_peer
def test_the_peer_benchmark_reports_every_method_side_by_side(tmp_path, vocabulary):
    out = tmp_path / "peer.json"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "peer.py"), "--frames", "6",
                    "--json", str(out)], check=True, capture_output=True, timeout=600,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})
    result = json.loads(out.read_text())
    # the code version at the top (make check-results), beside the methods
    assert result.pop("code") == cache.code_version()
    assert set(result) == {"rovlib fast", "rovlib paper", "orbslam3 stereo"}
    for r in result.values():
        assert set(r["error_median"]) == {"u", "v", "w", "p", "q", "r", "distance"}
        assert 0 <= r["valid_share"] <= 1 and r["wall_ms"]["runs"] == 5
        assert r["cpu_ms_median"] > 0
    assert result["orbslam3 stereo"]["failure"] == ""


@pytest.mark.slow
@needs_peer
def test_featureless_frames_before_and_after_tracking_are_invalid_with_orbslam3s_state(
        vocabulary, recording):
    calibration = calibration_io.load(recording / "calib.yaml")
    frames = pairs(recording)[:10]
    blank = np.full_like(frames[0][0], 128)
    with orbslam3.OrbSlam3Stereo(calibration, vocabulary) as peer:
        before = [peer.process(blank, blank) for _ in range(2)]
        tracked = [peer.process(left, right) for left, right in frames[:5]]
        lost = [peer.process(blank, blank) for _ in range(3)]
        again = [peer.process(left, right) for left, right in frames[5:]]
        states = [frame.state for frame in peer.frames]
    assert states[:2] == ["NOT_INITIALIZED"] * 2
    assert all("ORB-SLAM3 not initialized" == e.reason for e in before)
    assert [e.valid for e in tracked] == [False, True, True, True, True]
    assert all(not e.valid and e.reason.startswith("ORB-SLAM3 ") for e in lost)
    assert all(s != "OK" for s in states[7:10]), states
    for e in before + lost:
        assert np.all(e.twist == 0) and e.distance_m == 0 and not e.distance_valid
    # tracking resumes (a new map or relocalisation); the first interval after the loss is never
    # differenced across the gap
    assert not again[0].valid
    assert any(e.valid for e in again[1:]), [e.reason for e in again]


@needs_peer
def test_a_peer_that_cannot_start_says_why_and_keeps_its_log(tmp_path):
    with pytest.raises(RovlibError, match="did not start.*Vocabulary file not found"):
        orbslam3.OrbSlam3Stereo(simulated_calibration(), tmp_path / "missing.txt",
                                workdir=tmp_path / "work")
    assert (tmp_path / "work" / "peer.log").is_file()
    assert (tmp_path / "work" / "orbslam3_stereo.yaml").is_file()


@pytest.mark.slow
@needs_peer
def test_a_skipped_frame_is_one_longer_interval_as_the_loop_sets_dt(vocabulary, recording):
    calibration = calibration_io.load(recording / "calib.yaml")
    truth = read_truth(recording / "truth.csv")
    frames = pairs(recording)[:12]
    with orbslam3.OrbSlam3Stereo(calibration, vocabulary) as peer:
        estimates = []
        for k in (0, 1, 2, 3, 4, 6, 7, 8, 10, 11):  # frames 5 and 9 never arrive
            peer.dt = 0.2 if k in (0, 1, 2, 3, 4, 7, 8, 11) else 0.4
            estimates.append((k, peer.process(*frames[k])))
        stamps = [frame.t for frame in peer.frames]
    assert stamps == pytest.approx([0, 0.2, 0.4, 0.6, 0.8, 1.2, 1.4, 1.6, 2.0, 2.2])
    surge_after_gap = [e.twist[1] for k, e in estimates if k in (6, 10)]
    true = [(truth["v"][k - 2] + truth["v"][k - 1]) / 2 for k in (6, 10)]  # mean over 0.4 s
    assert all(e.valid for _, e in estimates[1:])
    assert np.allclose(surge_after_gap, true, atol=0.01)


# --- in the closed loop: the column orbslam3-stereo ---------------------------------------------

def peer_settings(vocabulary, **changes):
    import dataclasses

    from rovlib.studies import comparison_columns

    return dataclasses.replace(comparison_columns.column_settings("orbslam3-stereo"),
                               vocabulary=str(vocabulary), **changes)


class PeerWatch:
    """``on_loop`` that keeps the peer's process (and runs ``action(t, process)`` each loop)."""

    def __init__(self, action=None):
        self.processes, self.action = [], action

    def __call__(self, row, frame, pilot):
        process = pilot.vision._process
        if process is not None and process not in self.processes:
            self.processes.append(process)
        if self.action is not None:
            self.action(row["t"], process)


def assert_no_peer_left(watch):
    assert watch.processes, "the peer never ran"
    for process in watch.processes:
        assert process.poll() is not None, f"peer {process.pid} left running"
    children = subprocess.run(["ps", "-o", "pid=,args=", "--ppid", str(os.getpid())],
                              capture_output=True, text=True).stdout
    assert str(orbslam3.SERVER) not in children, children


@pytest.mark.slow
@needs_peer
def test_orbslam3_stereo_in_the_closed_loop_measures_against_truth(vocabulary):
    from rovlib.live import loop
    from rovlib.control import missions

    peer_cpu_s = []  # the peer's CPU time after each loop, as the kernel counts it

    def read_proc(t, process):
        fields = Path(f"/proc/{process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        peer_cpu_s.append((int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"))

    watch = PeerWatch(read_proc)
    log = loop.run(missions.scenario("variable-surge", 0.2), 8.0, peer_settings(vocabulary),
                   on_loop=watch)
    assert_no_peer_left(watch)
    s = log.summary
    assert s["non_finite_commands"] == 0 and s["peer_failure"] == ""
    # Table 6's CPU per loop includes the peer's (its utime + stime in /proc, all its threads):
    # from the second loop to the last, the peer's CPU the loop logged is what the kernel counted
    # for that process, within what its local mapping thread may still have been doing at the two
    # ends (measured: 2.396 s logged against 2.390 s counted over 39 loops)
    logged = float(np.sum(log["ms_peer_cpu"][2:])) / 1e3
    counted = peer_cpu_s[-1] - peer_cpu_s[1]
    print(f"peer CPU logged {logged:.3f} s, counted {counted:.3f} s over {len(log) - 2} loops")
    assert logged == pytest.approx(counted, rel=0.1, abs=0.1), (logged, counted)
    assert np.all(log["loop_cpu_ms"][1:] >= log["ms_peer_cpu"][1:])
    assert s["vision_valid_fraction"] >= 0.9 and s["peer_lost_frames"] <= 2
    assert all(np.isfinite(s[f"iae_{q}"]) for q in ("heading", "surge", "distance"))
    valid = log["vision_valid"] == 1
    surge = np.abs(log["surge_raw_m_s"] - log["surge_m_s"])[valid]  # against the vehicle's truth
    distance_ok = log["distance_valid"] == 1
    distance = np.abs(log["distance_raw_m"] - log["distance_m"])[distance_ok]
    # measured (8 s, 41 loops, machine under load): surge median 5-7, p90 17-22 mm/s (the
    # start, accelerating from rest, is the larger part); distance median 0.2, p90 0.5 mm
    assert np.median(surge) < 0.018 and np.percentile(surge, 90) < 0.05, surge
    assert np.median(distance) < 0.0006 and np.percentile(distance, 90) < 0.0015, distance
    # the loop waits for the peer: its round trip is inside the vision time, and the peer's CPU
    # for the frame is logged beside it
    peer = log["ms_peer"][1:]
    assert np.all(np.isfinite(peer)) and np.all(peer <= log["ms_vision"][1:] + 1e-6)
    assert np.all(log["ms_vision"][1:] <= log["loop_ms"][1:] + 1e-6)
    assert np.nanmedian(log["ms_peer_cpu"][1:]) > 0
    print(f"orbslam3-stereo in the loop: surge error median {np.median(surge) * 1e3:.1f} mm/s, "
          f"p90 {np.percentile(surge, 90) * 1e3:.1f}; distance median "
          f"{np.median(distance) * 1e3:.2f} mm; loop median {np.median(log['loop_ms'][1:]):.0f} "
          f"ms, peer CPU {np.nanmedian(log['ms_peer_cpu'][1:]):.0f} ms")


@pytest.mark.slow
@needs_peer
@pytest.mark.parametrize("fault", ["kill", "hang"])
def test_a_peer_that_dies_or_hangs_mid_flight_gives_the_safe_state_never_nan(vocabulary, fault):
    from rovlib.live import loop
    from rovlib.control import missions

    def strike(t, process):
        if abs(t - 1.0) < 1e-6:
            os.kill(process.pid, signal.SIGKILL if fault == "kill" else signal.SIGSTOP)

    watch = PeerWatch(strike)
    log = loop.run(missions.scenario("variable-surge", 0.2), 6.0, peer_settings(vocabulary),
                   on_loop=watch)
    assert_no_peer_left(watch)
    t, status = log["t"], log["status"]
    commands = np.column_stack([log[c] for c in ("yaw_command", "surge_command",
                                                 "heave_command")])
    assert np.all(np.isfinite(commands)) and log.summary["non_finite_commands"] == 0
    assert log["vision_valid"][(t > 0) & (t <= 1.0)].all()  # tracking until the fault
    after = t > 1.0
    assert not log["vision_valid"][after].any() and not log["distance_valid"][after].any()
    reason = "exited" if fault == "kill" else "did not answer"
    assert reason in log.summary["peer_failure"]
    assert all("ORB-SLAM3 peer failed" in s for s in status[after])
    # the existing degradation: hold for the vision timeout (2 s), then the safe state (surge 0,
    # the depth held on the pressure sensor)
    safe = log["safe"] == 1
    assert not safe[t <= 3.0].any() and safe[t >= 3.4].all()
    assert np.all(log["surge_command"][safe] == 0)
    assert all(s.startswith("safe: no valid vision") for s in status[safe])


@pytest.mark.slow
@needs_peer
def test_a_peer_hung_in_real_time_brings_the_safe_state_within_the_vision_timeout(vocabulary):
    # paced by the wall clock, the loop cannot wait the lockstep's 10 s for a silent peer:
    # it gives up after the vision timeout less a period, and the next loop is safe
    from rovlib.live import loop
    from rovlib.control import missions

    def strike(t, process):
        if t >= 1.0 and not watch.struck:
            os.kill(process.pid, signal.SIGSTOP)
            watch.struck = True

    watch = PeerWatch(strike)
    watch.struck = False
    log = loop.run(missions.scenario("variable-surge", 0.2), 5.0, peer_settings(vocabulary),
                   on_loop=watch, realtime=True)
    assert_no_peer_left(watch)
    assert "did not answer within 1.8 s" in log.summary["peer_failure"]
    wall, valid, safe = log["wall_s"], log["vision_valid"] == 1, log["safe"] == 1
    last_valid = wall[valid][-1]
    first_safe = wall[safe & (wall > last_valid)][0]
    # the hung loop waits 1.8 s; the loop after it (ticks missed meanwhile are skipped) is safe
    assert first_safe - last_valid <= 2.0 + 2 * 0.2 + 0.3, (last_valid, first_safe)
    assert np.all(np.isfinite(np.column_stack([log[c] for c in ("yaw_command",
                                                                   "surge_command")])))


@needs_peer
@pytest.mark.parametrize("interruption", [KeyboardInterrupt, RuntimeError])
def test_the_peer_ends_with_a_run_that_is_interrupted_or_fails(vocabulary, interruption):
    from rovlib.live import loop
    from rovlib.control import missions

    def stop(t, process):
        if t >= 0.4:
            raise interruption("stop")

    watch = PeerWatch(stop)
    with pytest.raises(interruption):
        loop.run(missions.scenario("variable-surge", 0.2), 5.0, peer_settings(vocabulary),
                 on_loop=watch)
    assert_no_peer_left(watch)


def test_without_the_peer_asking_for_it_is_one_line_naming_make_peers(monkeypatch, tmp_path,
                                                                       capsys):
    from rovlib.cli import main

    monkeypatch.setenv("ROVLIB_PEER_PYTHON", str(tmp_path / "missing" / "python"))
    for argv in (["experiment", "--table", "4", "--method", "orbslam3-stereo", "--duration", "1",
                  "--out", str(tmp_path / "t4.csv")],
                 ["live", "--scenario", "constant-surge", "--method", "orbslam3-stereo",
                  "--duration", "1", "--log", str(tmp_path / "run.csv")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "make peers" in err, err
        assert "Traceback" not in err
    assert not (tmp_path / "t4_flights.csv").exists() or \
        len((tmp_path / "t4_flights.csv").read_text().splitlines()) <= 1


def test_the_real_orbslam3_and_its_analogue_are_two_labelled_columns():
    from rovlib.live import loop_settings
    from rovlib.studies import comparison_columns, experiments

    real, analogue = comparison_columns.COLUMNS["orbslam3-stereo"], comparison_columns.COLUMNS["stereo-vo"]
    assert real.paper == analogue.paper == "stereo-vo"  # both the paper's "SLAM stereo"
    assert real.method in loop_settings.PEER_METHODS and real.config == "orbslam3"
    assert "orbslam3-stereo" not in comparison_columns.parse_methods("all")  # all: no peer needed
    assert comparison_columns.parse_methods("all,orbslam3-stereo")[-1] == "orbslam3-stereo"
    assert "real ORB-SLAM3" in experiments._label("orbslam3-stereo")
    assert "analogue" in experiments._label("stereo-vo")
    assert "analogue" not in experiments._label("stereo-fast")
    flights = [{"column": c, "scenario": "combined", "speed_m_s": 0.2, "seed": seed, "loops": 11,
                "loop_ms_mean": ms, "loop_ms_median": ms, "loop_ms_p99": ms,
                "peer_cpu_ms_mean": cpu}
               for c, seed, ms, cpu in (("stereo-vo", 0, 50.0, float("nan")),
                                        ("orbslam3-stereo", 0, 90.0, 60.0),
                                        ("orbslam3-stereo", 1, 80.0, 50.0))]
    times = experiments.loop_times(flights)
    assert times["orbslam3-stereo"]["peer_cpu_ms"] == pytest.approx(55.0)
    assert times["orbslam3-stereo"]["paper_ms"] == 191.0
    table = experiments.table6_markdown(times)
    assert "| 85.0 |" in table and "| 55.0 |" in table and "| – |" in table
