"""The result cache's single runs and study results (``rovlib.studies.cache.run``, ``remember``): a run or a
result is read back only for exactly what made it, by the same code; what is read back is what
computing it anew gives. Runs are counted by wrapping ``rovlib.live.loop.run``."""

import itertools
import math

import numpy as np
import pytest

from rovlib.live import loop, loop_settings
from rovlib.studies import cache, envelope, feature_comparison, tuning
from rovlib.core.images import Frame
from rovlib.control import missions

SECONDS = 1.0  # five loops


@pytest.fixture
def flown(monkeypatch):
    """The (scenario name, duration, settings) of every run actually flown."""
    runs = []
    fly = loop.run

    def counting(scenario, duration=None, settings=loop_settings.LoopSettings(), *args, **kwargs):
        runs.append((scenario.name, duration, settings))
        return fly(scenario, duration, settings, *args, **kwargs)

    monkeypatch.setattr(loop, "run", counting)
    return runs


def timing(name: str) -> bool:
    return name.startswith("ms_") or name in ("wall_s", "loop_ms", "loop_cpu_ms") or "_ms_" in name \
        or "overrun" in name


def same_log(a, b, timings=True):
    """Every column and summary value equal (NaN equal to NaN); without ``timings`` those that
    are a measured time left out."""
    kept = [k for k in a.columns if timings or not timing(k)]
    return a.columns.keys() == b.columns.keys() and all(
        np.array_equal(np.asarray(a[k]), np.asarray(b[k]), equal_nan=k != "status")
        for k in kept) and {k: v for k, v in a.summary.items() if timings or not timing(k)} == \
        {k: v for k, v in b.summary.items() if timings or not timing(k)}


def test_a_run_is_flown_once_and_read_back_as_flown(flown):
    truth = loop_settings.LoopSettings(measurement="truth")
    first = cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    again = cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    assert len(flown) == 1 and same_log(first, again)
    # the independent truth: the same run flown anew, with no cache at all
    assert same_log(again, loop.run(missions.scenario("combined", 0.2), SECONDS, truth),
                    timings=False)


@pytest.mark.slow
def test_anything_that_changes_a_run_flies_it_anew(flown):
    truth = loop_settings.LoopSettings(measurement="truth")
    cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    changed = [(missions.scenario("combined", 0.1), SECONDS, truth),  # the scenario's speed
               (missions.scenario("survey", 0.2), SECONDS, truth),  # another scenario
               (missions.scenario("combined", 0.2), 2 * SECONDS, truth),  # the duration
               (missions.scenario("combined", 0.2), SECONDS,  # a setting deep inside
                loop_settings.LoopSettings(measurement="truth", gains={"surge_ki": 0.3},
                                  controller="rovlib")),
               (missions.scenario("combined", 0.2), SECONDS,
                loop_settings.LoopSettings(measurement="truth", seed=1)),
               (missions.envelope(0.3, 0.2), SECONDS, truth),
               (missions.envelope(0.3, 0.2, fast_yaw=True), SECONDS, truth),
               (tuning.step_scenario("heading", SECONDS), SECONDS, truth)]
    for scenario, duration, settings in changed:
        cache.run(scenario, duration, settings)
    assert len(flown) == 1 + len(changed)
    for scenario, duration, settings in changed:  # and each is then kept
        cache.run(scenario, duration, settings)
    assert len(flown) == 1 + len(changed)


def test_a_run_of_other_code_or_a_torn_entry_is_flown_again(flown, monkeypatch):
    truth = loop_settings.LoopSettings(measurement="truth")
    cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    [entry] = cache.entries(kinds=(cache.RUNS,))
    entry.write_bytes(entry.read_bytes()[:100])  # torn
    cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    assert len(flown) == 2
    monkeypatch.setattr(cache, "code_version", lambda: "0" * 16)
    cache.run(missions.scenario("combined", 0.2), SECONDS, truth)
    assert len(flown) == 3


def test_a_scenario_made_by_hand_or_the_cache_off_flies_every_time(flown, monkeypatch):
    truth = loop_settings.LoopSettings(measurement="truth")
    made = missions.scenario("combined", 0.2)
    by_hand = missions.Scenario("mine", None, ("heading",), 0.1, 5.0, "", made._profile)
    cache.run(by_hand, SECONDS, truth)
    cache.run(by_hand, SECONDS, truth)
    assert len(flown) == 2 and cache.entries() == []
    monkeypatch.setenv("ROVLIB_CACHE", "off")
    cache.run(made, SECONDS, truth)
    cache.run(made, SECONDS, truth)
    assert len(flown) == 4


@pytest.mark.slow
def test_equal_recipes_ask_equal_setpoints_and_different_profiles_have_different_recipes():
    """What makes a run's key sound: a recipe says everything that shapes the profile."""
    made = [missions.scenario(n, s) for n in missions.NAMES for s in (0.1, 0.2)]
    made += [missions.envelope(d, s, y, t) for d in (0.2, 0.45) for s in (0.1, 0.2)
             for y in (False, True) for t in (20.0, 30.0)]
    made += [tuning.step_scenario(c, t) for c in tuning.STEPS for t in (20.0, 25.0)]
    made += [missions.scenario("envelope", 0.2, 0.45)]  # the same as envelope(0.45, 0.2)

    def profile(s):
        return s.duration_s, [tuple(vars(s.setpoints(k * 0.05)).values())
                              for k in range(int(s.duration_s * 20) + 10)]
    for a, b in itertools.combinations(made, 2):
        same = cache.canonical(a.recipe) == cache.canonical(b.recipe)
        assert same == (profile(a) == profile(b) and a.name == b.name), (a.recipe, b.recipe)


def test_a_result_is_computed_once_nan_and_all():
    calls = []

    def compute():
        calls.append(1)
        return {"valid": 100.0, "surge": math.nan, "cells": (1, 2)}
    first = cache.remember({"what": "a study", "frames": 4}, compute)
    again = cache.remember({"what": "a study", "frames": 4}, compute)
    assert len(calls) == 1 and first["cells"] == again["cells"] == [1, 2]  # as JSON says it
    assert math.isnan(again["surge"]) and again["valid"] == 100.0
    cache.remember({"what": "a study", "frames": 5}, compute)
    assert len(calls) == 2


def test_a_result_of_other_code_or_peer_is_computed_again(monkeypatch):
    calls = []

    def compute():
        calls.append(1)
        return [len(calls)]
    cache.remember({"what": "a study"}, compute, peer=True)
    monkeypatch.setattr(cache, "peer_version", lambda: "0" * 16)
    assert cache.remember({"what": "a study"}, compute, peer=True) == [2]
    assert cache.remember({"what": "a study"}, compute) == [3]  # without the peer: its own key
    monkeypatch.setattr(cache, "code_version", lambda: "0" * 16)
    assert cache.remember({"what": "a study"}, compute) == [4]
    assert len(cache.entries(kinds=(cache.RESULTS,))) == 4


@pytest.mark.slow
def test_an_envelope_cell_is_measured_once_with_reuse_and_always_without(monkeypatch):
    rendered = []
    render = envelope.render

    def counting(spec, frames, seed=0):
        rendered.append(spec)
        return render(spec, frames, seed)
    monkeypatch.setattr(envelope, "render", counting)
    specs = [("pool", 0.45, 0.2)]
    first = envelope.run(specs, 3, use_peer=False, reuse=True)
    again = envelope.run(specs, 3, use_peer=False, reuse=True)
    assert len(rendered) == 1 and again == first
    fresh = envelope.run(specs, 3, use_peer=False)  # measured anew: the same but the CPU times
    assert len(rendered) == 2
    for method, metrics in fresh["pool 0.45 m 0.2 m/s"].items():
        kept = again["pool 0.45 m 0.2 m/s"][method]
        assert {k: v for k, v in kept.items() if k != "cpu_ms"} == \
            pytest.approx({k: v for k, v in metrics.items() if k != "cpu_ms"}, nan_ok=True)


def test_a_feature_comparison_is_reused_only_on_the_same_pixels(monkeypatch):
    rng = np.random.default_rng(0)
    image = cv2_blur(rng.integers(0, 256, (240, 320), dtype=np.uint8))
    frames = [Frame("a", image)]
    made = []
    compare = feature_comparison.compare

    def counting(*args, **kwargs):
        made.append(kwargs.get("reuse", False))
        return compare(*args, **kwargs)
    monkeypatch.setattr(feature_comparison, "compare", counting)
    options = dict(changes=["identity", "rotation"], methods=["orb"], enhancements=["none"])
    first = feature_comparison.compare(frames, "warps", reuse=True, **options)
    again = feature_comparison.compare(frames, "warps", reuse=True, **options)
    assert made.count(False) == 1 and again.rows == first.rows
    fresh = feature_comparison.compare(frames, "warps", **options)
    assert [r["correct_matches"] for r in fresh.rows] == [r["correct_matches"] for r in again.rows]
    changed = image.copy()
    changed[0, 0] ^= 1  # one grey level of one pixel
    feature_comparison.compare([Frame("a", changed)], "warps", reuse=True, **options)
    assert made.count(False) == 3


def cv2_blur(image):
    import cv2

    return cv2.GaussianBlur(image, (0, 0), 1.5)
