"""The command lines of the scripts beside the package (benchmarks/, results/): a user's mistake
ends in one line and exit status 2 before any work, and writes nothing; input the package refuses
further in is one line too (benchmarks/benchmark_cli.py). The argument types are checked on
generated values (Hypothesis, derandomized) against what each promises."""

import argparse
import importlib.util
import math
import string
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rovlib.core.errors import RovlibError

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))  # the scripts take benchmark_cli by name
import benchmark_cli as cli  # noqa: E402

TOKENS = st.one_of(st.integers(-10**6, 10**6).map(str), st.floats().map(str),
                   st.text(string.printable, max_size=10),
                   st.sampled_from(["nan", "inf", "-inf", "1e309", "0", "-0", "1", "0.5", "1,2",
                                    ",", " 3 , 4 ", "", "-1", "1e3", "0x10"]))


def script(folder: str, name: str):
    """FOLDER/NAME.py (benchmarks, results, docs), a script rather than a module, loaded by path."""
    path = ROOT / folder / f"{name}.py"
    sys.path.insert(0, str(path.parent))  # results' scripts import each other by name
    spec = importlib.util.spec_from_file_location(f"{folder}_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(TOKENS)
def test_each_argument_type_returns_what_it_promises_or_refuses_in_a_line(text):
    for kind, holds in ((cli.count, lambda v: isinstance(v, int) and v >= 1),
                        (cli.seed, lambda v: isinstance(v, int) and v >= 0),
                        (cli.seeds, lambda v: v and all(isinstance(s, int) and s >= 0
                                                        for s in v)),
                        (cli.positive, lambda v: math.isfinite(v) and v > 0)):
        try:
            value = kind(text)
        except argparse.ArgumentTypeError as error:
            assert "\n" not in str(error) and str(error)
        else:
            assert holds(value), (kind.__name__, text, value)


def test_output_and_input_paths(tmp_path):
    assert cli.output_file(str(tmp_path / "x.json")) == tmp_path / "x.json"
    for wrong, says in ((tmp_path / "no" / "x.json", "does not exist"), (tmp_path, "is a folder")):
        with pytest.raises(argparse.ArgumentTypeError, match=says):
            cli.output_file(str(wrong))
    assert cli.folder(str(tmp_path)) == tmp_path
    with pytest.raises(argparse.ArgumentTypeError, match="does not exist"):
        cli.folder(str(tmp_path / "no"))


BENCHMARKS = ("campaign_engines", "control_presets", "enhancement", "fuzzy", "hull_transfer",
              "identification", "imu_validity", "peer", "pipeline", "render",
              "sensor_covariance", "simulator", "stereo_matching", "vehicle_characteristics")
# (script, arguments, what its one line says): each kind of mistake in each script, every one a
# run of minutes or a traceback at its end before
MISTAKES = [
    ("campaign_engines", ["--seeds", "0"], "--seeds"), ("campaign_engines", ["--tables", "9"],
                                                         "--tables"),
    ("campaign_engines", ["--duration", "-1"], "--duration"),
    ("control_presets", ["--seeds", "a"], "--seeds"), ("control_presets", ["--only", "loop"],
                                                       "--only"),
    ("control_presets", ["--rate", "inf"], "--rate"), ("control_presets", ["--jobs", "0"], "--jobs"),
    ("enhancement", ["--repeats", "0"], "--repeats"), ("fuzzy", ["--points", "-4"], "--points"),
    ("hull_transfer", ["--seeds", "1,x"], "--seeds"), ("hull_transfer", ["--hulls", "nautilus"],
                                                       "--hulls"),
    ("hull_transfer", ["--models", "no-such-folder"], "--models"),
    ("identification", ["--dev-seed", "-1"], "--dev-seed"),
    ("identification", ["--test-seeds", ","], "--test-seeds"),
    ("imu_validity", ["--seconds", "nan"], "--seconds"), ("peer", ["--frames", "0"], "--frames"),
    ("peer", ["--start", "1e9"], "--start"), ("pipeline", ["--start", "-2"], "--start"),
    ("pipeline", ["--start", "59", "--frames", "60"], "--start"),
    ("render", ["--pairs", "x"], "--pairs"), ("sensor_covariance", ["--frames", "0"], "--frames"),
    ("simulator", ["--loops", "-1"], "--loops"), ("stereo_matching", ["--repeats", "0"],
                                                  "--repeats"),
    ("vehicle_characteristics", ["--dt", "0"], "--dt"),
]


def test_every_benchmark_script_has_its_mistakes_listed():
    listed = {name for name, *_ in MISTAKES}
    assert listed == set(BENCHMARKS) == {p.stem for p in (ROOT / "benchmarks").glob("*.py")
                                         if p.stem != "benchmark_cli"}


@pytest.mark.parametrize("name, argv, says", MISTAKES)
def test_a_mistake_is_one_line_before_any_work(name, argv, says, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what a script writes by default lands here, to be seen
    with pytest.raises(SystemExit) as stop:
        script("benchmarks", name).main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and says in err, err
    assert not list(tmp_path.iterdir())


# where each script writes its results: a file in a folder that is not there, or a folder
OUTPUTS = {**{name: ("--json", "no/out.json") for name in BENCHMARKS},
           "control_presets": ("--out", "."), "hull_transfer": ("--md", "no/table.md"),
           "identification": None}  # its --out is a stem whose folder it makes


@pytest.mark.parametrize("name", [n for n in BENCHMARKS if OUTPUTS[n]])
def test_an_output_it_cannot_write_is_refused_before_any_work(name, capsys, tmp_path,
                                                             monkeypatch):
    monkeypatch.chdir(tmp_path)
    option, target = OUTPUTS[name]
    with pytest.raises(SystemExit) as stop:
        script("benchmarks", name).main([option, target])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.count("\n") == 1 and option in err, err
    assert not list(tmp_path.iterdir())


def test_run_turns_input_the_package_refuses_into_one_line(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["benchmarks/peer.py"])

    def refused():
        raise RovlibError("frames must be at least 1, got 0")

    def interrupted():
        raise KeyboardInterrupt

    assert cli.run(refused) == 2
    assert capsys.readouterr().err == "peer.py: error: frames must be at least 1, got 0\n"
    assert cli.run(interrupted) == 130
    assert capsys.readouterr().err == "peer.py: interrupted\n"
    assert cli.run(lambda: 0) == 0

    def bug():
        raise KeyError("a bug")

    with pytest.raises(KeyError):  # a bug keeps its traceback
        cli.run(bug)


def test_peers_given_no_logs_keeps_the_published_summaries(tmp_path, capsys):
    page = tmp_path / "orbslam3.md"
    page.write_text((ROOT / "results" / "orbslam3.md").read_text())
    summaries = tmp_path / "flights_orbslam3_mono_summaries.json"
    summaries.write_text('{"code": "x", "a flight": {}}\n')
    before = {p: p.read_bytes() for p in (page, summaries)}
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as stop:
        script("results", "peers").main(["--page", str(page), "--summaries-from",
                                         str(tmp_path / "empty")])
    assert stop.value.code == 2 and "holds no seed-0 flight log" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in (page, summaries)} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([page.name, summaries.name,
                                                                 "empty"])


def test_the_cli_reference_names_a_missing_folder(capsys, tmp_path):
    with pytest.raises(SystemExit) as stop:
        script("docs", "cli_reference").main(["--out", str(tmp_path / "no" / "cli.md")])
    assert stop.value.code == 2 and "does not exist" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("name, argv", [("headline", ["--readme", "no-such.md"]),
                                        ("benches", ["--readme", "no-such.md"]),
                                        ("publish", ["no-such.csv"]),
                                        ("peers", ["--page", "no-such.md"])])
def test_results_scripts_name_a_missing_file(name, argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        script("results", name).main(argv)
    assert stop.value.code == 2 and "does not exist" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_what_a_script_writes_is_whole_or_not_at_all(tmp_path):
    path = tmp_path / "result.json"
    cli.write_json({"median_ms": 1.5}, path)
    assert path.read_text() == '{\n  "median_ms": 1.5\n}' and path.stat().st_mode & 0o777 == 0o644
    with pytest.raises(TypeError):  # not JSON: the file before stays, nothing is left beside it
        cli.write_json({"median_ms": object()}, path)
    assert path.read_text() == '{\n  "median_ms": 1.5\n}' and list(tmp_path.iterdir()) == [path]
    cli.write_json({"x": 1}, None)  # no --json: nothing
    assert list(tmp_path.iterdir()) == [path]


def test_the_fewest_pairs_render_warms_up_on_what_it_has(tmp_path, capsys):
    out = tmp_path / "render.json"  # --pairs 1 was an IndexError in the two warm-up renders
    assert script("benchmarks", "render").main(["--pairs", "1", "--scene", "flat",
                                                "--conditions", "none", "--json", str(out)]) == 0
    assert "1 pairs each" in capsys.readouterr().out and "flat" in out.read_text()


@pytest.mark.skipif(importlib.util.find_spec("cosmic_ray") is not None,
                    reason="the mutation extra is installed here")
def test_mutation_testing_without_its_extra_says_how_to_get_it():
    import subprocess

    done = subprocess.run([sys.executable, str(ROOT / "mutation" / "run.py"), "run"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
    assert "cosmic_ray is not installed; make mutation installs" in done.stderr
