"""``quadftc simulate``: one scenario in one process (no sockets), the same code the daemons run."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quadftc.lab.flight_dir import write_flight_dir
from quadftc.lab.mcap_export import write_flight_mcap
from quadftc.lab.scenario import ScenarioError, add_scenario_arguments, scenario_from_args
from quadftc.lab.simulate import simulate
from quadftc.lab.ulog_export import meta_from_summary, write_flight_ulog
from quadftc.lab.verdict import verdict_line
from quadlaws.registry import label
from quadrotor.jit import announce_first_compile

DESCRIPTION = ("Fly one scenario in-process: the paper's model, fault, controller and saturation filter, stepped "
               "as the lockstep stack steps them. Writes summary.json, flight.csv and the paper-style plots "
               "(states, control inputs, motor w^2) to --out, and prints a one-line verdict. "
               "Exit code 0 completed, 1 crashed, 2 bad input.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    p.add_argument("--out", default=None, help="flight directory (default flights/<controller>-g<gamma>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--ulog", default=None, metavar="PATH", help="also write the flight as a ULog (docs/records.md)")
    p.add_argument("--mcap", default=None, metavar="PATH", help="also write the flight as an MCAP for Foxglove")


def run(args: argparse.Namespace) -> int:
    try:
        sc = scenario_from_args(args)
    except ScenarioError as exc:
        print(f"quadftc simulate: {exc}", file=sys.stderr)
        return 2
    announce_first_compile()
    result = simulate(sc)
    out = Path(args.out) if args.out else Path("flights") / f"{label(sc.controller.law)}-g{sc.fault.gamma:g}"
    write_flight_dir(out, result.data, result.summary, plots=not args.no_plots)
    if args.ulog or args.mcap:
        meta = meta_from_summary(result.summary)
        if args.ulog:
            write_flight_ulog(Path(args.ulog), result.data, meta)
        if args.mcap:
            write_flight_mcap(Path(args.mcap), result.data, meta)
    if args.json:
        print(json.dumps(result.summary, indent=2))
    else:
        print(verdict_line(result.summary))
        print(f"flight directory: {out}  ({result.summary['real_time_factor']:.0f}x real time)")
    return 0 if result.summary["completed"] else 1
