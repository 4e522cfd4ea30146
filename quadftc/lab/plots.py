"""PNG plots in the manner of the paper's figures: states (Figs. 3/6), control inputs (Figs. 4/7), motor w^2
(Figs. 5/8), a comparison of controllers (Fig. 6) and survival against gamma (Fig. 9)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from quadftc.lab.fault_effect import fault_effect
from quadftc.lab.flight_data import FlightData
from quadftc.lab.law_colors import law_colors
from quadlaws.registry import display_name

FAULT_COLOR = "tab:orange"
# The smallest span an axis shows: a state that barely moves is drawn flat, not its float noise magnified
# (psi held to 1e-5 degrees would otherwise fill the panel).
MIN_SPAN = {"m": 0.5, "deg": 2.0}


def _corner_times(summary: dict[str, Any]) -> list[float]:
    """The times of Table 3's points after the start: where the reference turns a corner or jumps."""
    times = summary.get("settings", {}).get("schedule", {}).get("times_s", [])
    return [float(t) for t in times if t > 0.0]


def _fault_line(ax: Any, summary: dict[str, Any]) -> None:
    """Table 3's point times as thin grey lines; the fault onset as a thick orange one with the faulted span shaded,
    so the two read apart even where they coincide."""
    for t in _corner_times(summary):
        ax.axvline(t, color="0.65", ls="--", lw=0.7, zorder=0)
    f = summary["fault"]
    if f["kind"] != "none":
        ax.axvline(f["onset_s"], color=FAULT_COLOR, ls="-", lw=2.0, alpha=0.8, zorder=1)
        lo, hi = ax.get_xlim()
        ax.axvspan(f["onset_s"], hi, color=FAULT_COLOR, alpha=0.06, lw=0, zorder=0)
        ax.set_xlim(lo, hi)


def _marker_legend(ax: Any, summary: dict[str, Any], **where: Any) -> None:
    """Legend entries for the markers of :func:`_fault_line`, saying when the onset coincides with a corner."""
    handles = [Line2D([], [], color="0.65", ls="--", lw=0.7, label="Table 3 point time (corner)")]
    f = summary["fault"]
    if f["kind"] != "none":
        same = any(abs(t - f["onset_s"]) < 1e-9 for t in _corner_times(summary))
        handles.append(Line2D([], [], color=FAULT_COLOR, lw=2.0,
                              label=f"fault onset {f['onset_s']:g} s" + (" (= a corner time)" if same else "")))
    ax.legend(handles=[*ax.get_legend_handles_labels()[0], *handles], fontsize=7, **({"loc": "best"} | where))


def _min_span(ax: Any, span: float) -> None:
    lo, hi = ax.get_ylim()
    if hi - lo < span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _crash_line(ax: Any, summary: dict[str, Any], color: str = "k") -> None:
    if summary.get("crash"):
        ax.axvline(summary["crash"]["time_s"], color=color, ls="--", lw=0.8)


def _mark(ax: Any, summary: dict[str, Any]) -> None:
    _crash_line(ax, summary)
    _fault_line(ax, summary)
    ax.grid(alpha=0.3)


def _save(fig: Any, path: Path, title: str, bottom: float = 0.03) -> None:
    fig.suptitle(title)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_states(data: FlightData, summary: dict[str, Any], path: Path) -> None:
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    t, x = data.t, data.x
    for ax, (i, ri, name) in zip(axes[:, 0], ((6, 0, "x [m]"), (8, 1, "y [m]"), (10, 2, "z [m]")), strict=True):
        ax.plot(t, x[:, i], label="state")
        ax.plot(t, data.ref[:, ri], "k--", lw=0.9, label="reference")
        ax.set_ylabel(name)
        _min_span(ax, MIN_SPAN["m"])
    for ax, (i, name, refcol) in zip(axes[:, 1], ((0, "phi [deg]", 0), (2, "theta [deg]", 1), (4, "psi [deg]", None)),
                                     strict=True):
        ax.plot(t, np.degrees(x[:, i]))
        if refcol is not None:
            ax.plot(t, np.degrees(data.att_ref[:, refcol]), "k--", lw=0.9)
        else:
            ax.plot(t, np.degrees(data.ref[:, 9]), "k--", lw=0.9)
        ax.set_ylabel(name)
        _min_span(ax, MIN_SPAN["deg"])
    for ax in axes.flat:
        _mark(ax, summary)
    _marker_legend(axes[0, 0], summary)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    _save(fig, path, _title(summary, "states"))


def plot_inputs(data: FlightData, summary: dict[str, Any], path: Path) -> None:
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    lim = summary["settings"]["actuator_limits"]
    for i, (ax, name) in enumerate(zip(axes, ("F [N]", "tau_phi [N m]", "tau_theta [N m]", "tau_psi [N m]"),
                                       strict=True)):
        ax.plot(data.t, data.u_cmd[:, i], color="0.6", lw=0.8, label="controller command")
        ax.plot(data.t, data.u_sat[:, i], label="after saturation filter")
        ax.axhline(lim["hi"][i], color="r", ls=":", lw=0.8)
        ax.axhline(lim["lo"][i], color="r", ls=":", lw=0.8)
        span = max(abs(lim["hi"][i]), abs(lim["lo"][i]))
        finite = data.u_cmd[np.isfinite(data.u_cmd[:, i]), i]
        top = max(np.max(np.abs(finite)) if finite.size else 0.0, 1e-3 * span)  # noise below 0.1 % of the limit: flat
        ax.set_ylim(-min(1.2 * top, 1.2 * span) if lim["lo"][i] < 0 else -0.05 * span, min(1.2 * top, 1.2 * span))
        ax.set_ylabel(name)
        _mark(ax, summary)
    _marker_legend(axes[0], summary)
    axes[-1].set_xlabel("t [s]")
    _save(fig, path, _title(summary, "control inputs"))


def plot_motors(data: FlightData, summary: dict[str, Any], path: Path) -> None:
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(data.t, data.w2_cmd[:, i], color="0.6", lw=0.8, label="commanded")
        ax.plot(data.t, data.w2[:, i], label="applied")
        ax.plot(data.t, data.w2_cap[:, i], "r:", lw=0.9, label="limit")
        ax.set_ylabel(f"w{i + 1}^2")
        ax.set_ylim(-20, summary["settings"]["airframe"]["w2_max"] * 1.08)
        _mark(ax, summary)
    _marker_legend(axes[0], summary, loc="lower center", ncol=5)
    axes[-1].set_xlabel("t [s]")
    effect = fault_effect(data, summary)
    if effect is not None:
        fig.text(0.5, 0.005, effect.words(), ha="center", va="bottom", fontsize=9, color=FAULT_COLOR)
    _save(fig, path, _title(summary, "motor w^2 (paper units)"))


def plot_flight(data: FlightData, summary: dict[str, Any], out_dir: Path) -> list[Path]:
    paths = [out_dir / "states.png", out_dir / "inputs.png", out_dir / "motors.png"]
    plot_states(data, summary, paths[0])
    plot_inputs(data, summary, paths[1])
    plot_motors(data, summary, paths[2])
    return paths


def plot_comparison(flights: list[tuple[FlightData, dict[str, Any]]], path: Path, title: str) -> None:
    """Fig. 6 style: x, y, z, psi and the 3-D path of several controllers on one figure."""
    fig = plt.figure(figsize=(12, 8))
    axes = [fig.add_subplot(3, 2, i) for i in (1, 3, 5, 2, 4)]
    ax3 = fig.add_subplot(3, 2, 6)
    effects = []
    colors = law_colors(s["controller"] for _, s in flights)
    for data, summary in flights:
        c = colors[summary["controller"]]
        label = display_name(summary["controller"]) + (f" (crashed at {summary['crash']['time_s']:.2f} s)"
                                                 if summary.get("crash") else "")
        effect = fault_effect(data, summary)
        if effect is not None:
            effects.append(f"{display_name(summary['controller'])}: {effect.words()}")
        for ax, i in zip(axes[:3], (6, 8, 10), strict=True):
            ax.plot(data.t, data.x[:, i], color=c, label=label)
        axes[3].plot(data.t, np.degrees(data.x[:, 4]), color=c)
        axes[4].plot(data.t, np.degrees(np.max(np.abs(data.x[:, [0, 2]]), axis=1)), color=c)
        ax3.plot(data.x[:, 6], data.x[:, 8], color=c, label=label)
        for ax in axes:
            _crash_line(ax, summary, c or "k")
    data0, s0 = max(flights, key=lambda f: len(f[0].t))
    for ax, ri in zip(axes[:3], (0, 1, 2), strict=True):
        ax.plot(data0.t, data0.ref[:, ri], "k--", lw=0.8, label="reference")
    ax3.plot(data0.ref[:, 0], data0.ref[:, 1], "k--", lw=0.8)
    for ax, name in zip(axes, ("x [m]", "y [m]", "z [m]", "psi [deg]", "tilt [deg]"), strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        _min_span(ax, MIN_SPAN["deg" if "deg" in name else "m"])
        _fault_line(ax, s0)
        ax.set_xlabel("t [s]")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_aspect("equal", adjustable="datalim")
    ax3.grid(alpha=0.3)
    _marker_legend(axes[0], s0)
    if effects:
        fig.text(0.5, 0.005, "\n".join(effects), ha="center", va="bottom", fontsize=9, color=FAULT_COLOR)
    _save(fig, path, title, bottom=0.02 + 0.025 * len(effects))


def plot_survival(results: dict[str, dict[str, Any]], path: Path, title: str, hover_bound: float | None) -> None:
    """Survival (1 completed, 0 crashed) and RMS error against gamma for each controller."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    colors = law_colors(results)
    for i, (law, r) in enumerate(results.items()):
        g = np.asarray(r["gammas"])
        ok = np.asarray(r["completed"], dtype=float)
        c = colors[law]
        a1.step(g, ok + 0.03 * i, where="mid", color=c, label=display_name(law))
        rms = np.asarray(r["rms_position_error_m"], dtype=float)
        a2.plot(g, np.where(ok > 0, rms, np.nan), "o-", ms=2, color=c, label=display_name(law))
    for ax in (a1, a2):
        if hover_bound is not None and 0 < hover_bound < 1:
            ax.axvline(hover_bound, color="k", ls=":", lw=1)
        ax.grid(alpha=0.3)
    if hover_bound is not None:
        a1.text(hover_bound, 0.5, f" hover bound {hover_bound:.4f}", fontsize=8)
    a1.set_yticks([0, 1], ["crashed", "completed"])
    a1.legend(fontsize=8)
    a2.set_ylabel("RMS position error [m]")
    a2.set_xlabel("gamma (motor w^2 cap = (1 - gamma) w2max)")
    _save(fig, path, title)


def plot_over(per: dict[str, dict[str, dict[str, Any]]], flag: str, path: Path, title: str) -> None:
    """For each value of a swept flag: the largest gamma each controller survives, and its best RMS error."""
    values = list(per)
    xs = np.arange(len(values))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    laws = list(next(iter(per.values())))
    colors = law_colors(laws)
    for i, law in enumerate(laws):
        c = colors[law]
        best = [per[v][law]["max_gamma_ok"] for v in values]
        a1.plot(xs + 0.05 * i, [np.nan if b is None else b for b in best], "o-", color=c, label=display_name(law))
        rms = []
        for v in values:
            r = per[v][law]
            ok = [e for e, done in zip(r["rms_position_error_m"], r["completed"], strict=True) if done]
            rms.append(min(ok) if ok else np.nan)
        a2.plot(xs + 0.05 * i, rms, "o-", color=c, label=display_name(law))
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    a1.set_ylabel("largest gamma survived")
    a1.legend(fontsize=8)
    a2.set_ylabel("best RMS position error [m]")
    a2.set_xticks(xs, values)
    a2.set_xlabel(f"--{flag}")
    _save(fig, path, title)


def _title(summary: dict[str, Any], what: str) -> str:
    f = summary["fault"]
    fault = (f"motor {f['motor']} {f['kind']} gamma={f['gamma']:g} at t={f['onset_s']:g} s" if f["kind"] != "none"
             else "no fault")
    verdict = "completed" if summary["completed"] else (
        f"crashed at {summary['crash']['time_s']:.2f} s" if summary.get("crash") else "incomplete")
    s = summary["settings"]
    return (f"{display_name(summary['controller'])} {what}: {fault}, {verdict}\n"
            f"airframe {s['airframe']['name']}, reference {s['controller']['reference']}")
