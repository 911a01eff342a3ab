"""The figures check on tiny generated PNGs: equal, slightly off, different, resized, missing,
exempt, and the command line against a folder and against git."""

import io
import os
import subprocess

import numpy as np
from PIL import Image

from rovlib.studies import figures_check


def png(pixels: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def image(height=20, width=30, value=200):
    pixels = np.full((height, width, 3), value, np.uint8)
    pixels[5:10, 5:25] = (10, 80, 160)  # a blue bar
    return pixels


def test_decode_round_trips_rgb_as_rgba():
    decoded = figures_check.decode(png(image()))
    assert decoded.shape == (20, 30, 4) and decoded.dtype == np.uint8
    assert tuple(decoded[7, 7]) == (10, 80, 160, 255)


def test_difference_tolerates_rounding_but_not_content():
    a = figures_check.decode(png(image()))
    assert figures_check.difference(a, a.copy()) is None
    rounded = a.copy()
    rounded[..., :3] += 1  # every pixel off by 1: anti-aliasing rounding, within tolerance
    assert figures_check.difference(a, rounded) is None
    moved = figures_check.decode(png(np.roll(image(), 3, axis=1)))
    why = figures_check.difference(a, moved)
    assert why is not None and "pixels differ" in why
    one = a.copy()
    one[0, 0, 0] = 0  # a single pixel of 600: above the share tolerance
    assert figures_check.difference(a, one) is not None
    assert figures_check.difference(a, one, share_tolerance=0.01) is None
    resized = figures_check.decode(png(image(width=31)))
    assert figures_check.difference(a, resized) == "size 30x20 against 31x20"


def test_compare_sorts_figures_into_same_differ_missing_and_exempt():
    committed = {"a": png(image()), "b": png(image()), "gone": png(image()), "timing": png(image())}
    drawn = {"a": png(image()), "b": png(image(value=100)), "new": png(image()),
             "timing": png(image(value=0))}
    report = figures_check.compare(drawn, committed, exempt={"timing": "a measured time"})
    assert report.same == ["a"]
    assert list(report.differ) == ["b"]
    assert report.only_drawn == ["new"] and report.only_committed == ["gone"]
    assert report.exempt == {"timing": "a measured time"}
    assert not report.ok
    assert figures_check.compare({"a": drawn["a"], "timing": drawn["timing"]},
                                 {"a": committed["a"], "timing": committed["timing"]},
                                 exempt={"timing": "a measured time"}).ok


def test_the_exempt_list_names_existing_figures_with_a_reason():
    top = figures_check.TOP / "figures"
    for name, reason in figures_check.TIMING_FIGURES.items():
        assert (top / f"{name}.png").exists() and reason


def test_command_line_against_a_folder(tmp_path, capsys):
    drawn, committed = tmp_path / "drawn", tmp_path / "committed"
    drawn.mkdir(), committed.mkdir()
    for folder in (drawn, committed):
        (folder / "00_x.png").write_bytes(png(image()))
    assert figures_check.main(["--drawn", str(drawn), "--against", str(committed)]) == 0
    (drawn / "01_y.png").write_bytes(png(image()))
    (committed / "01_y.png").write_bytes(png(image(value=90)))
    assert figures_check.main(["--drawn", str(drawn), "--against", str(committed)]) == 1
    assert "DIFFERS            01_y" in capsys.readouterr().out
    assert figures_check.main(["--drawn", str(drawn), "--against", str(committed), "--only", "00_"]) == 0


def test_command_line_against_git_and_the_reproduce_stamp(tmp_path, capsys):
    repo = tmp_path / "repo"
    (repo / "figures").mkdir(parents=True)
    (repo / "figures" / "00_x.png").write_bytes(png(image()))

    def git(*args):
        return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)

    git("init", "-q")
    git("add", "figures")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "figures")
    assert figures_check.git_figures("HEAD", repo=repo).keys() == {"00_x"}
    assert figures_check.compare(figures_check.folder_figures(repo / "figures"),
                                 figures_check.git_figures("HEAD", repo=repo)).ok
    stamp = tmp_path / "started"
    stamp.touch()
    os.utime(repo / "figures" / "00_x.png", (0, 0))  # drawn before the stamp: not redrawn
    code = figures_check.main(["--drawn", str(repo / "figures"), "--against", str(repo / "figures"),
                               "--redrawn-since", str(stamp)])
    assert code == 1 and "NOT REDRAWN        00_x" in capsys.readouterr().out
