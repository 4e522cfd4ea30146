"""One colour per law in every figure, the same law the same colour across figures (issue 24: a campaign drew
cismc and indi as two identical blue lines)."""

from __future__ import annotations

import matplotlib.colors as mcolors
import pytest

from quadftc.lab import plots
from quadftc.lab.campaign import plots as campaign_plots
from quadftc.lab.law_colors import PALETTE, law_color, law_colors
from quadlaws.registry import law_names


def test_the_built_in_laws_keep_the_colours_the_figures_always_drew():
    assert [law_color(n) for n in ("cismc", "pid", "aftc")] == ["tab:blue", "tab:red", "tab:green"]
    assert law_names()[:3] == ["cismc", "pid", "aftc"]


def test_each_law_of_a_figure_gets_its_own_colour_and_keeps_it_elsewhere():
    file_laws = [f"law{i}.py:LAW" for i in range(6)]  # more laws than CRC-32 can spread without a clash
    names = ["cismc", "pid", *file_laws]
    colors = law_colors(names)
    assert len(set(colors.values())) == len(names)
    assert colors["cismc"] == "tab:blue" and colors["pid"] == "tab:red"
    # a law's colour does not depend on which other laws share the figure, as long as they do not want it
    for n in names:
        assert law_colors([n])[n] == law_color(n)
    assert law_colors(["law0.py:LAW", "cismc"]) == {"law0.py:LAW": law_color("law0.py:LAW"), "cismc": "tab:blue"}
    assert set(colors.values()) <= set(PALETTE) and "tab:orange" not in PALETTE  # orange is the fault onset's


def _doc(laws: list[str]) -> dict:
    def entries(law: str) -> list[dict]:
        return [{"value": v, "survival": 1.0 - v if law == laws[0] else 1.0 - v / 2, "wilson95": [0.0, 1.0], "n": 4}
                for v in (0.1, 0.2, 0.3, 0.4)]

    return {"laws": {law: {} for law in laws}, "grid_axes": ["gamma", "fault_time"], "cells": [],
            "marginals": {"gamma": {law: entries(law) for law in laws},
                          "fault_time": {law: entries(law) for law in laws}}}


@pytest.fixture
def kept_figures(monkeypatch):
    """The figures a plot function draws, kept open for reading (it saves, then closes them)."""
    kept = []
    monkeypatch.setattr(campaign_plots.plt, "close", kept.append)
    return kept


def test_a_campaigns_survival_curves_draw_each_law_in_its_own_colour_in_every_figure(tmp_path, kept_figures):
    laws = ["cismc", "indi_from_a_file.py:LAW"]
    paths = campaign_plots.plot_survival_curves(_doc(laws), tmp_path)
    assert [p.name for p in paths] == ["survival_vs_gamma.png", "survival_vs_fault_time.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    per_figure = []
    for fig in kept_figures:
        (ax,) = fig.axes
        per_figure.append({ln.get_label().split(" (")[0]: mcolors.to_hex(ln.get_color()) for ln in ax.get_lines()})
    expected = {law: mcolors.to_hex(c) for law, c in law_colors(laws).items()}
    assert per_figure == [expected, expected]
    assert len(set(expected.values())) == 2


def test_the_sweep_figure_draws_each_law_in_its_own_colour(tmp_path, monkeypatch):
    kept = []
    monkeypatch.setattr(plots.plt, "close", kept.append)
    results = {law: {"gammas": [0.1, 0.2], "completed": [True, False], "rms_position_error_m": [0.02, 0.5]}
               for law in ("cismc", "my_law.py:LAW")}
    plots.plot_survival(results, tmp_path / "survival.png", "t", None)
    (fig,) = kept
    colors = {mcolors.to_hex(ln.get_color()) for ln in fig.axes[0].get_lines()}
    assert colors == {mcolors.to_hex(c) for c in law_colors(results).values()} and len(colors) == 2
