"""Campaigns on a Dask cluster (rovlib.studies.engine): on the loopback interface only, each test bounded
in time and closing all it starts. The same flights as joblib's, to the bit (they are seeded and
flown in lockstep), and a worker killed mid-campaign costs nothing but its running flights."""

import csv
import os
import signal
import threading
import time

import pytest

from rovlib.core import tables
from rovlib.studies import campaigns, engine
from rovlib.cli import main

pytest.importorskip("distributed")
psutil = pytest.importorskip("psutil")  # distributed's own dependency

DURATION = 2.0  # s a flight: ten loops of the cheapest column
IAE = ("iae_heading", "iae_surge", "iae_distance")
LIMIT_S = 120  # a hung cluster fails the test instead of hanging the suite


def bounded(function, limit=LIMIT_S):
    """``function()`` in a thread, its result; a failure if it takes longer than ``limit``."""
    outcome = {}

    def target():
        try:
            outcome["result"] = function()
        except BaseException as error:  # handed to the test's thread
            outcome["error"] = error

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(limit)
    assert not thread.is_alive(), f"still running after {limit} s"
    if "error" in outcome:
        raise outcome["error"]
    return outcome["result"]


def flight_rows(path):
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.slow
def test_a_local_cluster_flies_a_table_as_joblib_does(tmp_path, monkeypatch):
    monkeypatch.setenv("ROVLIB_CACHE", "off")  # both fly: the cluster's are not served to joblib
    out, flights = tmp_path / "t4.csv", tmp_path / "flights.csv"
    assert bounded(lambda: main(["experiment", "--table", "4", "--duration", str(DURATION),
                                 "--scheduler", "local", "--jobs", "2", "--out", str(out),
                                 "--flights", str(flights)])) == 0
    on_cluster = {(r["scenario"], r["speed_m_s"]): r for r in flight_rows(flights)}
    _, joblib_flights = campaigns.campaign((4,), ("stereo-fast",), 1, DURATION, n_jobs=1)
    assert len(on_cluster) == len(joblib_flights) == 4
    for f in joblib_flights:  # identical IAEs, as the flights file writes them
        row = on_cluster[(f["scenario"], tables._cell(f["speed_m_s"]))]
        assert [row[k] for k in IAE] == [tables._cell(f[k]) for k in IAE]
        assert int(row["loops"]) == f["loops"]


@pytest.mark.slow
def test_a_worker_killed_mid_campaign_costs_only_its_running_flights(tmp_path, monkeypatch):
    monkeypatch.setenv("ROVLIB_CACHE", "off")
    path = tmp_path / "flights.csv"
    with engine.connect("local", 2) as client:  # the cluster --scheduler local starts
        # on the loopback interface only: the scheduler, the nannies and the workers
        pids = [os.getpid(), *client.run(os.getpid).values()]
        listening = [c.laddr for p in pids for c in psutil.Process(p).net_connections("tcp")
                     if c.status == psutil.CONN_LISTEN]
        assert listening and all(address.ip == "127.0.0.1" for address in listening), listening
        outcome = {}

        def fly():
            outcome["result"] = campaigns.campaign(  # Table 5: one flight a seed
                (5,), ("stereo-fast",), 4, DURATION, flights_path=path,
                scheduler=client.scheduler.address)

        thread = threading.Thread(target=fly, daemon=True)
        thread.start()
        def running(dask_worker):  # in the worker: its process, and whether it flies now
            return os.getpid(), dask_worker.state.executing_count

        # mid-campaign: a flight is done, and a worker is flying another
        deadline, victim = time.monotonic() + LIMIT_S, None
        while victim is None and time.monotonic() < deadline and thread.is_alive():
            if path.exists() and len(flight_rows(path)) >= 1:
                busy = [w for w, keys in client.processing().items() if keys]
                states = client.run(running, workers=busy) if busy else {}
                victim = next((w for w, (_, flying) in states.items() if flying), None)
            time.sleep(0.02)
        assert victim is not None, "no worker was flying"
        done_before = len(flight_rows(path))
        os.kill(states[victim][0], signal.SIGKILL)
        thread.join(LIMIT_S)
        assert not thread.is_alive()
        assert done_before < 4  # killed mid-campaign
        assert states[victim][0] not in client.run(os.getpid).values()  # a new process
    rows, flights = outcome["result"]
    written = [(r["scenario"], r["speed_m_s"], r["seed"]) for r in flight_rows(path)]
    assert len(written) == len(set(written)) == 4  # every flight once: none lost, none twice
    assert sorted(written) == sorted((f["scenario"], tables._cell(f["speed_m_s"]), str(f["seed"]))
                                     for f in flights)
    assert [r["seeds"] for r in rows] == [4] * 3


def test_a_bad_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 2.0)
    out = str(tmp_path / "x.csv")
    for scheduler, said in (("tcp://127.0.0.1:1", "cannot connect to the Dask scheduler"),
                            ("nonsense", "not 'local' nor a Dask scheduler's address"),
                            ("udp://127.0.0.1:1", "not 'local' nor a Dask scheduler's address")):
        started = time.monotonic()
        assert main(["experiment", "--table", "5", "--duration", "1", "--scheduler", scheduler,
                     "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("rovlib: error: ") and said in err, err
        assert time.monotonic() - started < 30
    assert main(["experiment", "--table", "5", "--duration", "1", "--jobs", "0", "--out", out]) == 2
    assert "jobs must be" in capsys.readouterr().err
