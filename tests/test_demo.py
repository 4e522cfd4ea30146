"""The main job's story (``quadftc demo``): each case's verdicts, whether the fault bites, and the plots' markers.

The demo flies through the stack; these tests fly the same flags in-process (a lockstep flight is bit-identical
to ``simulate``, which tests/ground checks), so that a change which alters the story fails here in seconds.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pytest

from quadftc.cli import compare, demo
from quadftc.lab import plots
from quadftc.lab.fault_effect import fault_effect
from quadftc.lab.flight_data import FlightData
from quadftc.lab.scenario import scenario_from_args
from quadftc.lab.simulate import simulate


def _summary(gamma: float = 0.3, onset: float = 10.0, kind: str = "hard-over") -> dict:
    return {"fault": {"kind": kind, "motor": 1, "gamma": gamma, "onset_s": onset},
            "settings": {"airframe": {"w2_max": 800.0}, "schedule": {"times_s": [0.0, 10.0, 20.0, 30.0, 40.0]}}}


def _data(cmd1: np.ndarray, onset: float = 10.0, gamma: float = 0.3) -> FlightData:
    n = len(cmd1)
    d = FlightData.empty(n)
    d.t = np.arange(n) * 1.0
    d.w2_cmd[:] = 400.0
    d.w2_cmd[:, 0] = cmd1
    d.w2_cap[:] = 800.0
    d.w2_cap[d.t >= onset, 0] = (1.0 - gamma) * 800.0
    return d


def test_fault_effect_counts_the_periods_at_the_lowered_cap_after_the_onset():
    cmd = np.full(20, 400.0)
    cmd[3] = 700.0  # above 560 but before the onset: the cap was still 800
    cmd[[12, 13, 17]] = [560.0, 600.0, 800.0]
    e = fault_effect(_data(cmd), _summary())
    assert (e.motor, e.onset_s) == (1, 10.0)
    assert e.cap_ratio == pytest.approx(0.7)
    assert e.peak_command_ratio == pytest.approx(1.0)
    assert e.at_cap_fraction == pytest.approx(3 / 10)  # periods 10..19
    assert e.first_at_cap_s == 12.0 and e.bites
    assert (e.at_cap_periods, e.periods) == (3, 10)
    assert "from 12.00 s, in 3 of the 10 periods after the onset" in e.words()


def test_a_fault_whose_cap_is_never_reached_does_not_bite():
    cmd = np.full(20, 400.0)
    cmd[15] = 559.0
    e = fault_effect(_data(cmd), _summary())
    assert not e.bites and e.first_at_cap_s is None and e.at_cap_fraction == 0.0
    assert e.peak_command_ratio == pytest.approx(559.0 / 800.0)
    assert e.words().endswith("the fault did not bite")
    assert fault_effect(_data(cmd), _summary(kind="none")) is None


def _fly(flags: tuple[str, ...], law: str):
    p = argparse.ArgumentParser()
    compare.add_arguments(p)
    r = simulate(scenario_from_args(p.parse_args(list(flags)), law))
    return r.summary, fault_effect(r.data, r.summary)


@pytest.mark.parametrize("case", demo.CASES, ids=lambda c: c.name)
def test_each_case_of_the_demo_gives_the_verdicts_its_story_tells(case):
    for law, expected in case.expected.items():
        summary, effect = _fly(case.flags, law)
        assert ("completed" if summary["completed"] else "crashed") == expected, (case.name, law, summary["crash"])
        if case.name == "paper":  # the faithful reading: the fault never bites
            assert not effect.bites and effect.peak_command_ratio < 0.6
        else:
            assert effect.bites
    if case.name == "step":
        summary, _ = _fly(case.flags, "pid")
        assert summary["crash"]["reason"] == "ground impact" and 11.5 < summary["crash"]["time_s"] < 12.0


def test_the_step_case_bites_because_its_onset_meets_the_jump():
    """What the step case says of itself: the same fault from 15 s, in hover, does next to nothing (PID touches the
    cap for one period at the 30 s jump; 1 of 11 250 periods), and both laws finish."""
    flags = tuple(f if f != "10" else "15" for f in demo.CASES[1].flags)
    assert "--fault-time" in flags and flags[flags.index("--fault-time") + 1] == "15"
    for law in ("cismc", "pid"):
        summary, effect = _fly(flags, law)
        assert summary["completed"] and effect.at_cap_fraction < 1e-3


def test_onset_and_corners_are_drawn_apart_and_named_in_the_legend():
    fig, ax = plt.subplots()
    ax.plot([0, 60], [0, 1], label="state")
    plots._fault_line(ax, _summary(onset=10.0))
    plots._marker_legend(ax, _summary(onset=10.0))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["state", "Table 3 point time (corner)", "fault onset 10 s (= a corner time)"]
    styles = {(round(ln.get_xdata()[0], 6), ln.get_linestyle(), ln.get_color()) for ln in ax.get_lines()[1:]}
    assert (10.0, "-", plots.FAULT_COLOR) in styles and (10.0, "--", "0.65") in styles
    plt.close(fig)
    fig, ax = plt.subplots()
    plots._marker_legend(ax, _summary(onset=15.0))
    assert [t.get_text() for t in ax.get_legend().get_texts()][-1] == "fault onset 15 s"
    plt.close(fig)


def test_an_axis_does_not_magnify_float_noise():
    fig, ax = plt.subplots()
    ax.plot(np.arange(100), 1e-5 * np.sin(np.arange(100)))  # psi held to 1e-5 degrees
    plots._min_span(ax, plots.MIN_SPAN["deg"])
    lo, hi = ax.get_ylim()
    assert hi - lo == pytest.approx(2.0) and lo < 0 < hi
    ax.plot([0, 1], [0, 50])  # a real motion keeps its own span
    ax.relim()
    ax.autoscale()
    plots._min_span(ax, plots.MIN_SPAN["deg"])
    assert ax.get_ylim()[1] - ax.get_ylim()[0] > 50
    plt.close(fig)


@pytest.mark.processes
def test_an_unknown_case_is_refused_in_one_line():
    r = subprocess.run([sys.executable, "-m", "quadftc", "demo", "--cases", "paper,nope"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == "quadftc demo: case nope is not known; allowed: paper, step, aftc"
