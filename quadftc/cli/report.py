"""``quadftc report``: the paper's three experiments under each reading, as a markdown report with figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadftc.lab.plotting import INSTALL_HINT, matplotlib_missing
from quadftc.lab.report import Reading, default_readings, run_report
from quadftc.lab.scenario import ScenarioError, add_scenario_arguments, controllers_from_arg, scenario_from_args
from quadrotor.jit import announce_first_compile

DESCRIPTION = ("Re-run the paper's experiments (no fault; motor 1 hard-over gamma = 0.15 from 10 s; the largest gamma "
               "survived) for CISMC and PID under each reading of the paper's open points (airframe, reference, the "
               "yaw of Eq. 4), and write report.md with each claim beside what quadftc measured, the analytic hover "
               "bound and the figures. The other scenario flags set what every reading shares.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--out", default="flights/report", help="directory for report.md and figures/")
    p.add_argument("--airframes", default="paper,consistent-d", help="comma-separated airframes to cover")
    p.add_argument("--references", default="ramp,step,step-ahead", help="comma-separated reference readings")
    p.add_argument("--yaw-inversions", default="desired,measured", help="comma-separated Eq. (4) yaw readings")
    p.add_argument("--pid-presets", default="per-degree", help="comma-separated PID readings")
    p.add_argument("--resolution", type=float, default=0.005, help="gamma step of the sweeps")
    p.add_argument("--robustness-seeds", type=int, default=3, metavar="N",
                   help="seeded flights per cell of the robustness section (turbulence, mass mismatch, state noise; "
                        "docs/world.md); 0 leaves the section out")
    p.add_argument("--laws", default=None, metavar="A,B,...",
                   help="laws of the section beyond the paper and of the robustness section, names or "
                        "path/to/file.py:OBJECT (default: cismc, pid, aftc and every other registered law, "
                        "quadftc laws)")


def run(args: argparse.Namespace) -> int:
    try:
        base = scenario_from_args(args)
        readings = [Reading(a, r, y, pp) for a in args.airframes.split(",") for r in args.references.split(",")
                    for y in args.yaw_inversions.split(",") for pp in args.pid_presets.split(",")]
        for rd in readings:
            rd.scenario(base).schedule()
            rd.scenario(base).load_airframe()
            scenario_from_args(argparse.Namespace(**{**vars(args), "airframe": rd.airframe,
                                                     "reference": rd.reference, "yaw_inversion": rd.yaw_inversion,
                                                     "pid_preset": rd.pid_preset}))
        laws = controllers_from_arg(args.laws) if args.laws else None
    except (ScenarioError, ValueError) as exc:
        print(f"quadftc report: {exc}", file=sys.stderr)
        return 2
    if matplotlib_missing():
        print(f"quadftc report: the report's figures need matplotlib, which is not installed; {INSTALL_HINT}",
              file=sys.stderr)
        return 2
    announce_first_compile()
    if not 0 <= args.robustness_seeds <= 100:
        print(f"quadftc report: --robustness-seeds {args.robustness_seeds} is out of range; allowed 0-100",
              file=sys.stderr)
        return 2
    path = run_report(Path(args.out), readings or default_readings(["paper"]), base, args.resolution,
                      robustness_seeds=args.robustness_seeds, laws=laws)
    print(f"report: {path}")
    return 0
