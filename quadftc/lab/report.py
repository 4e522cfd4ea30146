"""The reproduction report: the paper's three experiments under each reading of what it leaves open.

Experiments (Section 4): (1) no fault, (2) motor 1 hard-over gamma = 0.15 from t = 10 s, (3) the largest gamma
each controller survives. The paper's claims: (1) both track the square, CISMC more accurately; (2) PID crashes
(yaw saturates) while CISMC completes; (3) CISMC survives up to gamma = 0.43 and crashes at 0.44, with at least
28 % more fault capacity than PID.
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from quadftc.lab.robustness import plot_robustness, robustness, robustness_markdown
from quadftc.lab.scenario import Scenario
from quadftc.lab.simulate import simulate
from quadftc.lab.sweep import gamma_grid, sweep
from quadlaws.registry import label, law_names
from quadrotor.fault import Fault

PAPER_GAMMA = 0.15
PAPER_CISMC_MAX = 0.43
# Beyond the paper (docs/aftc.md): the active law against the passive ones on these airframes.
AFTC_AIRFRAMES = ("paper", "physical")
AFTC_LAWS = ["cismc", "pid", "aftc"]


def beyond_laws() -> list[str]:
    """The laws of the section beyond the paper: quadftc's three, then every other registered law (docs/laws.md)."""
    return [*AFTC_LAWS, *(n for n in law_names() if n not in AFTC_LAWS)]


@dataclass(frozen=True)
class Reading:
    airframe: str
    reference: str
    yaw_inversion: str
    pid_preset: str = "per-degree"

    @property
    def label(self) -> str:
        return f"{self.airframe} / {self.reference} / yaw {self.yaw_inversion} / PID {self.pid_preset}"

    @property
    def slug(self) -> str:
        return f"{self.airframe}-{self.reference}-{self.yaw_inversion}-{self.pid_preset}"

    def scenario(self, base: Scenario) -> Scenario:
        ctrl = replace(base.controller, reference=self.reference, yaw_for_inversion=self.yaw_inversion,
                       pid_preset=self.pid_preset)
        return replace(base, airframe=self.airframe, controller=ctrl)


def default_readings(airframes: list[str]) -> list[Reading]:
    return [Reading(a, r, y) for a, r, y in itertools.product(airframes, ("ramp", "step", "step-ahead"),
                                                              ("desired", "measured"))]


def _outcome(s: dict[str, Any]) -> str:
    if s["completed"]:
        return f"completed (RMS {s['rms_position_error_m']:.3f} m)"
    c = s["crash"]
    return f"**crashed** at {c['time_s']:.2f} s ({c['reason']})" if c else "incomplete"


def _yaw(s: dict[str, Any]) -> str:
    return f"; yaw lost at {s['yaw_control_lost']['time_s']:.2f} s" if s.get("yaw_control_lost") else ""


def run_report(out: Path, readings: list[Reading], base: Scenario, resolution: float = 0.005,
               log: Any = sys.stderr, robustness_seeds: int = 3, laws: list[str] | None = None) -> Path:
    from quadftc.lab.plots import plot_comparison, plot_survival  # optional: matplotlib (the figures)

    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    gammas = gamma_grid(0.0, 1.0, resolution)
    rows = []
    t0 = time.perf_counter()
    for n, rd in enumerate(readings, 1):
        print(f"[{n}/{len(readings)}] {rd.label} ({time.perf_counter() - t0:.0f} s)", file=log, flush=True)
        sc = rd.scenario(base)
        nofault = {law: simulate(sc.with_controller(law)) for law in ("cismc", "pid")}
        faulted_sc = replace(sc, fault=Fault.hard_over(1, PAPER_GAMMA, 10.0))
        faulted = {law: simulate(faulted_sc.with_controller(law)) for law in ("cismc", "pid")}
        sw = sweep(sc.with_gamma(0.0), ["cismc", "pid"], gammas, show_progress=False)
        af = sc.load_airframe()
        plot_comparison([(r.data, r.summary) for r in nofault.values()], fig_dir / f"nofault-{rd.slug}.png",
                        f"no fault — {rd.label}")
        plot_comparison([(r.data, r.summary) for r in faulted.values()], fig_dir / f"gamma015-{rd.slug}.png",
                        f"motor 1 hard-over gamma = 0.15 from 10 s — {rd.label}")
        plot_survival(sw, fig_dir / f"survival-{rd.slug}.png", f"survival vs gamma — {rd.label}",
                      af.hover_gamma_bound)
        rows.append((rd, nofault, faulted, sw, af))
    aftc_rows = []
    laws = laws or beyond_laws()
    names = " / ".join(label(x).upper() for x in laws)
    for name in AFTC_AIRFRAMES:
        print(f"[aftc] survival vs gamma, {names}, airframe {name} ({time.perf_counter() - t0:.0f} s)",
              file=log, flush=True)
        sc = replace(base, airframe=name).with_gamma(0.0)
        sw = sweep(sc, laws, gammas, show_progress=False)
        af = sc.load_airframe()
        plot_survival(sw, fig_dir / f"survival-aftc-{name}.png",
                      f"survival vs gamma, {names} — airframe {name}, reference {sc.controller.reference}",
                      af.hover_gamma_bound)
        aftc_rows.append((name, sw, af, sc.fault.onset_s))
    extra: list[str] = []
    if robustness_seeds > 0:
        print(f"[robustness] turbulence, mass mismatch, state noise x {names}, {robustness_seeds} seeds "
              f"({time.perf_counter() - t0:.0f} s)", file=log, flush=True)
        res = robustness(base, laws, robustness_seeds)
        extra = robustness_markdown(res, base, robustness_seeds, plot_robustness(res, fig_dir))
    path = out / "report.md"
    text = _markdown(rows, base, resolution, time.perf_counter() - t0, aftc_rows, laws)
    if extra:
        head, sep, tail = text.rpartition("_Generated by")
        text = head + "\n".join(extra) + "\n" + sep + tail
    path.write_text(text)
    return path


def _claims(nofault: dict, faulted: dict, sw: dict) -> tuple[bool, bool, bool]:
    nf_c, nf_p = nofault["cismc"].summary, nofault["pid"].summary
    c1 = nf_c["completed"] and nf_p["completed"] and nf_c["rms_position_error_m"] < nf_p["rms_position_error_m"]
    c2 = faulted["cismc"].summary["completed"] and not faulted["pid"].summary["completed"]
    cm, pm = sw["cismc"]["max_gamma_ok"], sw["pid"]["max_gamma_ok"]
    c3 = cm is not None and abs(cm - PAPER_CISMC_MAX) <= 0.0101 and (pm is None or cm >= 1.28 * pm)
    return c1, c2, c3


def _aftc_markdown(aftc_rows: list, laws: list[str]) -> list[str]:
    names = " / ".join(label(x).upper() for x in laws)
    lines = [
        "## Beyond the paper: active fault tolerance and plug-in laws",
        "",
        "`aftc` is CISMC until its fault detection (ESC telemetry, or the acceleration residual) names a motor and",
        "its cap; it then allocates within the estimated limits (thrust, then roll/pitch, then yaw) and, when yaw is",
        "infeasible, gives it up and flies the square spinning (relaxed hover). See docs/aftc.md. The other laws",
        "are the registered plug-ins (`quadftc laws`; docs/laws.md), e.g. `pd` and `indi` of examples/laws. Same",
        "scenario as above otherwise.",
        "",
        f"| airframe | hover bound | max gamma {names} | first crash {names} | "
        "AFTC completed, worst RMS [m] | AFTC detection at the largest completed gamma past the bound |",
        "|---|---|---|---|---|---|",
    ]
    for name, sw, af, onset in aftc_rows:
        mx = " / ".join(str(sw[k]["max_gamma_ok"]) for k in laws)
        fc = " / ".join(str(sw[k]["first_gamma_crash"]) for k in laws)
        if "aftc" not in sw:
            lines.append(f"| {name} | {af.hover_gamma_bound:.4f} | {mx} | {fc} | — | — |")
            continue
        a = sw["aftc"]
        done = [(g, r) for g, ok, r in zip(a["gammas"], a["completed"], a["rms_position_error_m"], strict=True) if ok]
        worst = f"{len(done)} of {len(a['gammas'])}, {max(r for _, r in done):.3f}" if done else "none"
        past = [i for i, (g, ok) in enumerate(zip(a["gammas"], a["completed"], strict=True))
                if ok and g > af.hover_gamma_bound]
        det = "—"
        if past:
            i = past[-1]
            d = a["aftc"][i]["detected"]
            if d:
                det = (f"gamma {a['gammas'][i]:g}: motor {d['motor']}, {d['time_s'] - onset:.3f} s after onset, "
                       f"gamma estimate {d['gamma_estimate']:.3f}, RMS {a['rms_position_error_m'][i]:.3f} m")
        lines.append(f"| {name} | {af.hover_gamma_bound:.4f} | {mx} | {fc} | {worst} | {det} |")
    lines += [""]
    for name, *_ in aftc_rows:
        lines += [f"![survival {names}, {name}](figures/survival-aftc-{name}.png)", ""]
    return lines


def _markdown(rows: list, base: Scenario, resolution: float, wall: float, aftc_rows: list | None = None,
              laws: list[str] | None = None) -> str:
    af0 = rows[0][4]
    yes = {True: "yes", False: "no"}
    lines = [
        "# quadftc reproduction report",
        "",
        "The paper's three experiments (Section 4), re-run in-process by `quadftc report` under each reading of what",
        "the paper leaves open (`docs/readings.md`). Everything not named in a row is the default: control",
        f"{base.timing.control_rate_hz:g} Hz, RK4 at {base.timing.physics_rate_hz:g} Hz, filter tau "
        f"{base.controller.filter_tau:g} 1/s, fault onset 10 s, {base.duration_s:g} s flights, crash criteria of "
        "readings #14",
        f"(tilt > {base.criteria.max_tilt_deg:g} deg, ground impact after take-off, position error > "
        f"{base.criteria.max_position_error_m:g} m, non-finite state), sweep resolution {resolution:g}.",
        "",
        "## The paper's claims",
        "1. No fault: both track the square, CISMC more accurately (Fig. 3).",
        "2. gamma = 0.15 on motor 1 from t = 10 s: PID crashes (yaw saturates), CISMC completes (Fig. 6).",
        "3. CISMC survives up to gamma = 0.43 (crashes at 0.44), at least 28 % more than PID (Fig. 9).",
        "",
        "## The bound no passive controller can pass",
        f"With yaw held, Eq. (2) has the single hover solution w_i^2 = m g / (4 b) = {af0.hover_w2:.2f} for every",
        f"motor, so once (1 - gamma) * {af0.w2_max:g} < m g / (4 b), i.e. gamma > {af0.hover_gamma_bound:.4f},",
        "hover is impossible for any controller that holds yaw. The paper's 0.43 lies below it.",
        "",
        "## Results",
        "",
        "| reading (airframe / reference / Eq. 4 yaw / PID) | no fault RMS CISMC / PID [m] | gamma = 0.15: CISMC | "
        "gamma = 0.15: PID | max gamma CISMC / PID | first crash CISMC / PID | claims 1 / 2 / 3 |",
        "|---|---|---|---|---|---|---|",
    ]
    for rd, nofault, faulted, sw, _af in rows:
        c1, c2, c3 = _claims(nofault, faulted, sw)
        nf = " / ".join(f"{nofault[k].summary['rms_position_error_m']:.3f}"
                        + ("" if nofault[k].summary["completed"] else " (crashed)") for k in ("cismc", "pid"))
        mx = " / ".join(str(sw[k]["max_gamma_ok"]) + ("" if sw[k]["monotonic"] else "*") for k in ("cismc", "pid"))
        fc = " / ".join(str(sw[k]["first_gamma_crash"]) for k in ("cismc", "pid"))
        lines.append(f"| {rd.label} | {nf} | {_outcome(faulted['cismc'].summary)}{_yaw(faulted['cismc'].summary)} | "
                     f"{_outcome(faulted['pid'].summary)}{_yaw(faulted['pid'].summary)} | {mx} | {fc} | "
                     f"{yes[c1]} / {yes[c2]} / {yes[c3]} |")
    lines += [
        "",
        "`*` survival is not monotonic in gamma: some larger gamma completes again (see the survival figure).",
        "max gamma = the largest gamma below the first crash.",
        "",
        "## Figures",
        "",
    ]
    for rd, *_ in rows:
        lines += [f"### {rd.label}", "",
                  f"![no fault](figures/nofault-{rd.slug}.png)",
                  f"![gamma 0.15](figures/gamma015-{rd.slug}.png)",
                  f"![survival](figures/survival-{rd.slug}.png)", ""]
    if aftc_rows:
        lines += _aftc_markdown(aftc_rows, laws or AFTC_LAWS)
    lines += [f"_Generated by `quadftc report` in {wall:.0f} s._", ""]
    return "\n".join(lines)
