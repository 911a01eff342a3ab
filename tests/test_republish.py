"""results/republish.py: every result file has a step that writes it, a fresh step is skipped
(the run resumes), the first failure stops the run with its exit status, and each step's time is
added up in the times file."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from rovlib.studies import cache, results_check

ROOT = Path(__file__).resolve().parents[1]
CODE = cache.code_version()


@pytest.fixture(scope="module")
def republish():
    sys.path.insert(0, str(ROOT / "results"))  # it imports results/campaign.py by name
    spec = importlib.util.spec_from_file_location("republish", ROOT / "results" / "republish.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["republish"] = module  # its dataclass looks its module up by name
    spec.loader.exec_module(module)
    return module


def test_every_result_file_has_a_step_and_the_list_says_which_are_fresh(republish, capsys):
    written = [f for s in republish.STEPS for f in s.files]
    assert len(written) == len(set(written))  # no file written by two steps
    committed = {p.relative_to(results_check.RESULTS).as_posix()
                 for p in results_check.result_files(results_check.RESULTS)}
    # YAML carries no stamp (results_check: always unstamped): no step could make it fresh
    assert committed - set(written) <= {"identified/bluerov2.yaml", "identified/videoray.yaml"}
    assert republish.strays(results_check.RESULTS) <= set()  # the same, as republish sees it
    assert republish.main(["--list"]) == 0
    out = capsys.readouterr().out
    for step in republish.STEPS:
        assert f"    {step.command}\n" in out
        if step.files:  # the line's verdict is results_check's over the step's files
            fresh = all((results_check.RESULTS / f).is_file() and results_check.stamps_of(
                results_check.RESULTS / f).status(CODE) == "fresh" for f in step.files)
            line = next(t for t in out.splitlines() if t.startswith(step.name + " "))
            assert line.split(maxsplit=1)[1].startswith("fresh" if fresh else "to run (")
    assert out.rstrip().endswith(f"code version {CODE}")


def writer(folder: Path, name: str, code: str, status: int = 0, also: str = "") -> str:
    """A command that writes ``name`` (and ``also``) into ``folder`` stamped with ``code`` and
    exits ``status``, as republish's steps spell their commands (``python ...``)."""
    names = [str(folder / n) for n in (name, also) if n]
    program = (f"import json, pathlib, sys; [pathlib.Path(n).write_text(json.dumps("
               f"{{'code': {code!r}}})) for n in {names!r}]; sys.exit({status})")
    return f"python -c {json.dumps(program)}"


def test_a_run_skips_what_is_fresh_and_stops_at_the_first_failure(republish, monkeypatch,
                                                                  tmp_path, capsys):
    Step = republish.Step
    res = tmp_path / "results"  # the times file outside it, as build/ is outside results/
    res.mkdir()
    (res / "a.json").write_text(json.dumps({"code": CODE}))  # fresh: a is skipped
    (res / "b.json").write_text(json.dumps({"code": "0123456789abcdef"}))  # stale
    steps = (Step("a", writer(res, "ran_a.json", CODE), ("a.json",)),
             Step("b", writer(res, "b.json", CODE), ("b.json",)),
             Step("c", writer(res, "elsewhere.json", CODE, status=3), ("c.json",)),
             Step("d", writer(res, "d.json", CODE), ("d.json",)))
    monkeypatch.setattr(republish, "STEPS", steps)
    times = tmp_path / "times" / "times.json"
    assert republish.main(["--times", str(times)], folder=res) == 3  # c's own status
    assert not (res / "ran_a.json").exists() and not (res / "d.json").exists()
    assert json.loads((res / "b.json").read_text())["code"] == CODE
    spent = json.loads(times.read_text())
    assert set(spent) == {"b", "c"} and all(t["invocations"] == 1 for t in spent.values())
    assert all(t["wall_s"] > 0 and t["cpu_s"] > 0 for t in spent.values())  # a Python started
    err = capsys.readouterr().err
    assert "republish stopped at c (exit 3)" in err
    # the same command again: b is fresh now and skipped, c runs again (and fails again)
    assert republish.main(["--times", str(times)], folder=res) == 3
    assert json.loads(times.read_text())["c"]["invocations"] == 2 and \
        json.loads(times.read_text())["b"]["invocations"] == 1
    # --only runs a subset, fresh or not as ever; a step that ends well but leaves its file
    # stale stops the run too (it would run again on every resume)
    monkeypatch.setattr(republish, "STEPS", steps + (
        Step("e", writer(res, "e.json", "0123456789abcdef"), ("e.json",)),))
    assert republish.main(["--times", str(times), "--only", "d,e"], folder=res) == 1
    assert (res / "d.json").exists() and "e.json is not fresh" in capsys.readouterr().err
    # what a step leaves beside its files: a declared byproduct is moved out, anything else stops
    both = writer(res, "f.json", CODE, also="f.png")
    monkeypatch.setattr(republish, "STEPS", (Step("f", both, ("f.json",)),))
    assert republish.main(["--times", str(times)], folder=res) == 1
    assert "it left f.png in" in capsys.readouterr().err
    (res / "f.json").unlink()
    (res / "f.png").unlink()
    monkeypatch.setattr(republish, "STEPS", (Step("f", both, ("f.json",), ("f.png",)),))
    assert republish.main(["--times", str(times)], folder=res) == 0
    assert not (res / "f.png").exists() and (times.parent / "f.png").is_file()


def test_an_unknown_step_is_one_line(republish, capsys):
    with pytest.raises(SystemExit) as stop:
        republish.main(["--only", "campaign,nope"])
    err = capsys.readouterr().err.splitlines()
    assert stop.value.code == 2 and err[-1].startswith("results/republish.py: error: --only: "
                                                       "unknown step nope; known: campaign,")
