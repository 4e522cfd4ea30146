"""``quadftc sweep``: the largest gamma each controller survives, with survival at every gamma of the grid."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from quadftc.lab.plotting import plots_module
from quadftc.lab.scenario import (
    ScenarioError,
    add_scenario_arguments,
    controllers_from_arg,
    gains_for,
    scenario_from_args,
)
from quadftc.lab.sweep import gamma_grid, over_values, sweep, with_flag
from quadlaws.registry import display_name
from quadrotor.jit import announce_first_compile

DESCRIPTION = ("Sweep the fault size gamma on the batched in-process model (all gammas of the grid at once, the same "
               "code as simulate) and report, per controller, the largest gamma below the first crash "
               "(max_gamma_ok), the first gamma that crashes, and survival at every gamma (--grid), so "
               "non-monotonic survival is visible. Writes sweep.json and survival.png to --out.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p, multi_controller=True)
    p.add_argument("--gamma-min", type=float, default=0.0, help="lowest gamma")
    p.add_argument("--gamma-max", type=float, default=1.0, help="highest gamma")
    p.add_argument("--resolution", type=float, default=0.005, help="gamma step of the grid")
    p.add_argument("--grid", action="store_true", help="print survival at every gamma")
    p.add_argument("--json", action="store_true", help="print max_gamma_ok and first_gamma_crash as JSON")
    p.add_argument("--out", default="flights/sweep", help="directory for sweep.json and survival.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--over", default=None, metavar="FLAG=V1,V2,...",
                   help="repeat the sweep for each value of another scenario flag, e.g. "
                        "turbulence=none,light,moderate,severe, mass-scale=0.8,1,1.2, state-noise=none,px4-ekf, "
                        "fault-kind=hard-over,loss-of-effectiveness (docs/world.md)")
    p.set_defaults(parser_of_sweep=p)  # --over converts its values as this parser would


def run(args: argparse.Namespace) -> int:
    try:
        laws = controllers_from_arg(args.controller)
        sc = scenario_from_args(args, law=laws[0])
        for law in laws[1:]:
            scenario_from_args(args, law=law)  # each law's gains are read (and checked) before any flight
        args.gains_per_law = {law: gains_for(args.gains, law) for law in laws}
        gammas = gamma_grid(args.gamma_min, args.gamma_max, args.resolution)
        over: list[tuple[str, Any]] = []
        if args.over:
            parser = args.parser_of_sweep
            dest, values = over_values(parser, args, args.over)
            over = [(v, scenario_from_args(with_flag(parser, args, dest, v), law=laws[0])) for v in values]
    except (ScenarioError, ValueError) as exc:
        print(f"quadftc sweep: {exc}", file=sys.stderr)
        return 2
    announce_first_compile()
    if over:
        return _run_over(args, dest, over, laws, gammas)
    results = sweep(sc, laws, gammas, show_progress=not args.no_progress and not args.json,
                   gains=args.gains_per_law)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    af = sc.load_airframe()
    doc = {"scenario": {"motor": sc.fault.motor, "onset_s": sc.fault.onset_s, "kind": args.fault_kind,
                        "reference": sc.controller.reference, "airframe": sc.airframe,
                        "pid_preset": sc.controller.pid_preset, "yaw_inversion": sc.controller.yaw_for_inversion,
                        "duration_s": sc.duration_s},
           "hover_gamma_bound": af.hover_gamma_bound, "results": results}
    (out / "sweep.json").write_text(json.dumps(doc, indent=1) + "\n")
    plots = plots_module()
    if plots is not None:
        plots.plot_survival(results, out / "survival.png",
                            f"survival vs gamma, motor {sc.fault.motor} from t={sc.fault.onset_s:g} s, airframe "
                            f"{sc.airframe}, reference {sc.controller.reference}", af.hover_gamma_bound)
    if args.json:
        print(json.dumps({law: {"max_gamma_ok": r["max_gamma_ok"], "first_gamma_crash": r["first_gamma_crash"]}
                          for law, r in results.items()}, indent=2))
        return 0
    for law, r in results.items():
        mono = "" if r["monotonic"] else f" (non-monotonic: completes again up to {r['max_gamma_completed_anywhere']})"
        print(f"{display_name(law):>6}: survives gamma <= {r['max_gamma_ok']}, first crash at gamma = "
              f"{r['first_gamma_crash']}{mono}")
        if args.grid:
            for g, ok, tc, why in zip(r["gammas"], r["completed"], r["crash_time_s"], r["crash_reason"], strict=True):
                print(f"    gamma {g:.3f}: " + ("completed" if ok else f"crashed at {tc:.3f} s ({why})"))
    print(f"hover bound with yaw held (Eq. 2): gamma = {af.hover_gamma_bound:.4f}")
    print(f"written: {out / 'sweep.json'}, {out / 'survival.png'}")
    return 0


def _run_over(args: argparse.Namespace, dest: str, over: list[tuple[str, Any]], laws: list[str],
              gammas: Any) -> int:
    """The sweep repeated for each value of the --over flag: sweep.json holds every value's results."""
    per: dict[str, Any] = {}
    for value, sc in over:
        per[value] = sweep(sc, laws, gammas, show_progress=not args.no_progress and not args.json,
                   gains=args.gains_per_law)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    flag = dest.replace("_", "-")
    doc = {"over": {"flag": flag, "values": [v for v, _ in over]},
           "scenarios": {v: sc.settings() for v, sc in over}, "results": per}
    (out / "sweep.json").write_text(json.dumps(doc, indent=1) + "\n")
    plots = plots_module()
    if plots is not None:
        plots.plot_over(per, flag, out / "over.png", f"largest gamma survived and RMS error vs --{flag}")
    if args.json:
        print(json.dumps({v: {law: {"max_gamma_ok": r["max_gamma_ok"], "first_gamma_crash": r["first_gamma_crash"]}
                              for law, r in res.items()} for v, res in per.items()}, indent=2))
        return 0
    for v, res in per.items():
        for law, r in res.items():
            rms = [e for e, ok in zip(r["rms_position_error_m"], r["completed"], strict=True) if ok]
            print(f"--{flag} {v:>10}  {display_name(law):>6}: survives gamma <= {r['max_gamma_ok']}, first crash at "
                  f"gamma = {r['first_gamma_crash']}; RMS error {min(rms) if rms else float('nan'):.3f} m at best")
    print(f"written: {out / 'sweep.json'}" + (f", {out / 'over.png'}" if plots is not None else ""))
    return 0
