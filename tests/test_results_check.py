"""rovlib.studies.results_check (make check-results): which result file under a folder was made by
other code. Checked on result files written here, each with the stamps the test gives it, against
a code version the test names; the committed results/ are stale on purpose and not checked here."""

import json
import subprocess
import sys

import pytest

from rovlib.studies import cache, results_check

NOW = "0123456789abcdef"
OLD = "fedcba9876543210"
OLDER = "00000000000000aa"


def flights_csv(codes):
    return "scenario,seed,code,iae\n" + "".join(f"constant-heading,{i},{c},1.5\n"
                                                  for i, c in enumerate(codes))


@pytest.fixture
def folder(tmp_path):
    """One result file of each kind and state; the scripts beside them are not results."""
    (tmp_path / "fresh.csv").write_text(flights_csv([NOW] * 3))
    (tmp_path / "stale.csv").write_text(flights_csv([NOW, OLD, OLD, OLDER]))
    (tmp_path / "tables.csv").write_text("table,iae\n2,1.5\n")  # no code column
    (tmp_path / "mixed.csv").write_text(flights_csv([NOW, "", NOW]))
    (tmp_path / "fresh.jsonl").write_text("\n".join(json.dumps({"seed": i, "code": NOW})
                                                    for i in range(2)) + "\n")
    (tmp_path / "old.jsonl").write_text(json.dumps({"seed": 0}) + "\n" +
                                        json.dumps({"seed": 1, "code": OLD}) + "\n")
    (tmp_path / "bench.json").write_text(json.dumps({"frames": 5, "code": NOW}))
    (tmp_path / "envelope.json").write_text(json.dumps({"pool 0.2 m": {"valid": 1.0}}))
    (tmp_path / "page.md").write_text(f"334 flights, code version `{OLD}` (...).\n")
    (tmp_path / "notes.md").write_text("Measured at commit 1a454c3 (code version e4a498f8).\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "model.yaml").write_text("name: a hull\n")
    (tmp_path / "broken.json").write_text("{not json")
    (tmp_path / "publish.py").write_text(f"print('code `{OLD}`')\n")
    return tmp_path


def statuses(folder, code=NOW):
    return {s.name: s.status(code) for s in results_check.check(folder, code)}


def test_each_file_is_fresh_stale_or_unstamped_by_its_stamps(folder):
    assert statuses(folder) == {
        "fresh.csv": "fresh", "stale.csv": "stale", "tables.csv": "unstamped",
        "mixed.csv": "unstamped", "fresh.jsonl": "fresh", "old.jsonl": "stale",
        "bench.json": "fresh", "envelope.json": "unstamped", "page.md": "stale",
        "notes.md": "unstamped", "sub/model.yaml": "unstamped", "broken.json": "unreadable"}
    # against the old version, what was fresh is stale and the other way round
    assert statuses(folder, OLD)["fresh.csv"] == "stale"
    assert statuses(folder, OLD)["page.md"] == "fresh"


def test_a_stale_line_names_every_version_and_its_rows(folder):
    lines = {s.name: s.line(NOW) for s in results_check.check(folder, NOW)}
    assert lines["stale.csv"] == (f"stale      stale.csv: 2 rows of {OLD}, 1 row of {NOW} "
                                  f"(this code), 1 row of {OLDER}")
    assert lines["mixed.csv"] == (f"unstamped  mixed.csv: 2 rows of {NOW} (this code), "
                                  f"1 row without a code stamp")
    assert lines["old.jsonl"] == f"stale      old.jsonl: 1 row of {OLD}, 1 row without a code stamp"
    assert lines["tables.csv"].startswith("unstamped  tables.csv: no code stamp (wanted: a code")
    assert lines["broken.json"].startswith("unreadable broken.json: not a readable json file")


def test_the_command_prints_a_line_a_file_and_fails_while_any_is_not_fresh(folder, capsys):
    assert results_check.main(["--folder", str(folder), "--code", NOW]) == 1
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 12 + 1  # twelve result files, publish.py left out, the summary
    assert out[-1] == (f"{folder}: 3 fresh, 3 stale, 5 unstamped, 1 unreadable of 12 result "
                       f"files against code version {NOW}")
    assert not any("publish.py" in line for line in out)


def test_all_fresh_passes(tmp_path, capsys):
    (tmp_path / "flights.csv").write_text(flights_csv([NOW, NOW]))
    (tmp_path / "bench.json").write_text(json.dumps({"code": NOW}))
    assert results_check.main(["--folder", str(tmp_path), "--code", NOW]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"{tmp_path}: 2 fresh, 0 stale, "
                                                              f"0 unstamped of 2")


def test_by_default_it_compares_with_this_code(tmp_path):
    """A file stamped with this checkout's code_version is fresh, one of other code stale."""
    (tmp_path / "now.csv").write_text(flights_csv([cache.code_version()]))
    (tmp_path / "then.csv").write_text(flights_csv([OLD]))
    run = subprocess.run([sys.executable, "-m", "rovlib.studies.results_check", "--folder",
                          str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stderr
    assert run.stdout.splitlines()[:2] == [
        f"fresh      now.csv: 1 row of {cache.code_version()} (this code)",
        f"stale      then.csv: 1 row of {OLD}"]


@pytest.mark.parametrize("argv, said", [
    (["--folder", "no/such/folder"], "--folder no/such/folder: no such folder"),
    (["--code", "abc"], "--code wants a code version, 16 hex digits"),
])
def test_a_mistake_is_one_line(argv, said, capsys):
    with pytest.raises(SystemExit) as stop:
        results_check.main(argv)
    err = capsys.readouterr().err
    assert stop.value.code == 2 and said in err and len(err.strip().splitlines()) == 1
