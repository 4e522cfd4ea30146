"""``quadftc compare``: one scenario flown for each controller (CISMC and PID) through the real stack."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from quadftc.cli.fly import add_fly_arguments, fly_options, signal_exit, stop_on_signals
from quadftc.ground.flight_runner import EXIT_NOT_FLOWN, fly
from quadftc.ground.gcs import Interrupted
from quadftc.lab.plotting import plots_module
from quadftc.lab.scenario import ScenarioError, add_scenario_arguments, controllers_from_arg, scenario_from_args
from quadftc.lab.simulate import simulate
from quadftc.lab.verdict import new_accumulator, verdict_fields, verdict_line
from quadlaws.registry import display_name, label
from quadrotor.jit import announce_first_compile

DESCRIPTION = (
    "Fly one scenario once per controller (default CISMC, then PID) through the real stack, one after the "
    "other, each exactly as 'quadftc fly' does. Writes a flight directory per controller, compare.png (x, y, z, "
    "psi, tilt and the path of both, in the manner of the paper's Fig. 6), and a metrics table (verdict, crash "
    "time and reason, yaw-loss time, RMS/max/final position error, max tilt, motor saturation, wall time) printed "
    "and written as compare.md and compare.json. Each flight is also checked against 'quadftc simulate' of the "
    "same flags (column '= simulate'). Exit code 0 when every controller flew (whatever the verdicts), 2 when one "
    "could not fly."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p, multi_controller=True)
    add_fly_arguments(p)
    p.add_argument("--out", default=None, help="output directory (default flights/compare-g<gamma>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-check", action="store_true", help="do not run 'quadftc simulate' for the '= simulate' column")


def verdict_keys() -> tuple[str, ...]:
    return tuple(verdict_fields(new_accumulator(), 1.0))


def same_verdict(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The verdict fields in which two summaries differ (exact comparison, floats bit for bit)."""
    return [k for k in verdict_keys() if a.get(k) != b.get(k)]


def _pct(v: float) -> str:
    return f"{100.0 * v:.1f}"


def _opt(v: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def metrics_row(law: str, code: int, reason: str, s: dict[str, Any] | None, check: str) -> dict[str, Any]:
    if s is None or "rms_position_error_m" not in s:
        return {"controller": law, "verdict": "NOT FLOWN", "reason": reason, "exit_code": code}
    crash = s.get("crash")
    verdict = "completed" if s["completed"] else "CRASHED" if crash else "crashed (plant)" if code == 1 else \
        "incomplete"
    return {
        "controller": law, "verdict": verdict, "exit_code": code,
        "crash_time_s": crash["time_s"] if crash else None, "crash_reason": crash["reason"] if crash else
        (s.get("plant_crash_report") if code == 1 else None),
        "yaw_lost_s": s["yaw_control_lost"]["time_s"] if s.get("yaw_control_lost") else None,
        "rms_error_m": s["rms_position_error_m"], "max_error_m": s["max_position_error_m"],
        "final_error_m": s["final_position_error_m"], "max_tilt_deg": s["max_tilt_deg"],
        "motor_saturation_fraction": s["motor_saturation_fraction"], "flown_s": s["flown_s"],
        "wall_time_s": s["wall_time_s"], "real_time_factor": s.get("real_time_factor"), "equals_simulate": check,
        "reason": reason,
    }


HEADER = ("controller", "verdict", "crash t (s)", "crash reason", "yaw lost t (s)", "RMS err (m)", "max err (m)",
          "final err (m)", "max tilt (deg)", "motor sat % (1/2/3/4)", "flight wall (s)", "= simulate")


def table_lines(rows: list[dict[str, Any]]) -> list[str]:
    out = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(" --- " for _ in HEADER) + "|"]
    for r in rows:
        if r["verdict"] == "NOT FLOWN":
            cells = [display_name(r["controller"]), "NOT FLOWN", "-", r["reason"], *["-"] * (len(HEADER) - 4)]
        else:
            cells = [display_name(r["controller"]), r["verdict"], _opt(r["crash_time_s"]), r["crash_reason"] or "-",
                     _opt(r["yaw_lost_s"]), _opt(r["rms_error_m"]), _opt(r["max_error_m"]),
                     _opt(r["final_error_m"]), _opt(r["max_tilt_deg"], "{:.1f}"),
                     "/".join(_pct(v) for v in r["motor_saturation_fraction"]), _opt(r["wall_time_s"], "{:.1f}"),
                     r["equals_simulate"]]
        out.append("| " + " | ".join(str(c) for c in cells) + " |")
    return out


def run(args: argparse.Namespace) -> int:
    try:
        laws = controllers_from_arg(args.controller)
        scenarios = [scenario_from_args(args, law) for law in laws]
        if args.connect:
            raise ScenarioError("--connect is for 'quadftc fly': compare starts a companion per controller")
        sc0 = scenarios[0]
        out = Path(args.out) if args.out else Path("flights") / f"compare-g{sc0.fault.gamma:g}"
        opts = [fly_options(args, out / label(law), label=f"compare {label(law)}") for law in laws]
    except ScenarioError as exc:
        print(f"quadftc compare: {exc}", file=sys.stderr)
        return 2

    announce_first_compile()
    t0 = time.monotonic()
    outcomes = []
    try:
        with stop_on_signals():
            for sc, o in zip(scenarios, opts, strict=True):
                outcomes.append(fly(sc, o))
    except Interrupted as exc:
        return signal_exit(exc.signum, "compare")
    wall = time.monotonic() - t0
    rows = []
    for sc, oc in zip(scenarios, outcomes, strict=True):
        check = "not checked"
        if oc.summary is not None and "rms_position_error_m" in oc.summary and not args.no_check:
            diff = same_verdict(simulate(sc).summary, oc.summary)
            check = "yes (bit for bit)" if not diff else "NO: " + ", ".join(diff)
        rows.append(metrics_row(sc.controller.law, oc.code, oc.reason, oc.summary, check))
        if oc.summary is not None and "rms_position_error_m" in oc.summary:
            print(verdict_line(oc.summary))
        else:
            print(f"{display_name(sc.controller.law)}: could not fly: {oc.reason}")
    flown = [(oc.data, oc.summary) for oc in outcomes if oc.data is not None and oc.summary is not None]
    plots = plots_module() if flown and not args.no_plots else None
    if plots is not None:
        f = sc0.fault
        what = f"motor {f.motor} {f.kind}, gamma = {f.gamma:g} from t = {f.onset_s:g} s" if f.active_kind != "none" \
            else "no fault"
        names = " vs ".join(display_name(x) for x in laws)
        plots.plot_comparison(flown, out / "compare.png", f"{names} through the stack: "
                              f"{what}\nairframe {sc0.airframe}, reference {sc0.controller.reference}")
    lines = table_lines(rows)
    print("\n".join(lines))
    md = [f"# {' vs '.join(display_name(x) for x in laws)} through the stack", "",
          f"Scenario: {_scenario_words(sc0)}. Flown {'in real time' if args.realtime else 'in lockstep'}; "
          f"total wall time {wall:.1f} s.", "", *lines, ""]
    md += [f"- {display_name(r['controller'])}: {r['reason']}" for r in rows if r.get("reason")]
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.md").write_text("\n".join(md) + "\n")
    report = {"scenario": sc0.settings() | {"fault": sc0.fault.as_dict()}, "controllers": laws, "rows": rows,
              "wall_time_s": wall, "flights": {law: str(o.out) for law, o in zip(laws, opts, strict=True)}}
    (out / "compare.json").write_text(json.dumps(report, indent=2, allow_nan=False, default=_finite) + "\n")
    print(f"compare directory: {out}  (compare.md, compare.json{', compare.png' if flown and not args.no_plots else ''}"
          f"; one flight directory per controller; {wall:.1f} s wall)")
    return 2 if any(oc.code == EXIT_NOT_FLOWN for oc in outcomes) else 0


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def _scenario_words(sc: Any) -> str:
    f = sc.fault
    fault = (f"motor {f.motor} {f.kind} gamma {f.gamma:g} from t = {f.onset_s:g} s" if f.active_kind != "none"
             else "no fault")
    c = sc.controller
    return (f"{fault}; {sc.duration_s:g} s of {sc.mission_path.name}; reference {c.reference}; PID gains "
            f"{c.pid_preset}; airframe {sc.airframe}; {sc.timing.control_rate_hz:g} Hz control, "
            f"{sc.timing.physics_rate_hz:g} Hz physics; state source {sc.state_source}")
