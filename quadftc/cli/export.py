"""``quadftc export``: an existing flight directory (flight.csv, summary.json and, from ``fly``, plant.tlog) as a
ULog for PX4's tools or an MCAP for Foxglove (docs/records.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from quadftc.lab.flight_data import FlightData
from quadftc.lab.mcap_export import write_flight_mcap
from quadftc.lab.tlog_read import read_tlog
from quadftc.lab.ulog_export import meta_from_summary, write_flight_ulog
from quadrotor.cli_paths import PathError, check_output_file

DESCRIPTION = ("Convert a flight directory (quadftc simulate or fly: flight.csv and summary.json, and plant.tlog when "
               "there is one) into a ULog (--ulog: PX4 Flight Review, PlotJuggler, pyulog) and/or an MCAP (--mcap: "
               "Foxglove). Exit code 0 written, 2 bad input.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("flight_dir", metavar="FLIGHT_DIR", help="a flight directory with flight.csv and summary.json")
    p.add_argument("--ulog", nargs="?", const="", default=None, metavar="PATH",
                   help="write a ULog (default FLIGHT_DIR/export.ulg)")
    p.add_argument("--mcap", nargs="?", const="", default=None, metavar="PATH",
                   help="write an MCAP (default FLIGHT_DIR/export.mcap)")


def run(args: argparse.Namespace) -> int:
    d = Path(args.flight_dir)
    if args.ulog is None and args.mcap is None:
        print("quadftc export: say what to write: --ulog and/or --mcap", file=sys.stderr)
        return 2
    try:
        data = FlightData.load_csv(d / "flight.csv")
        summary = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        print(f"quadftc export: {d} is not a flight directory: {exc}", file=sys.stderr)
        return 2
    outs = {"ulog": (args.ulog, "export.ulg"), "mcap": (args.mcap, "export.mcap")}
    paths: dict[str, Path] = {}
    for what, (given, default) in outs.items():
        if given is not None:
            paths[what] = Path(given) if given else d / default
            try:
                check_output_file(f"--{what}", paths[what])
            except PathError as exc:
                print(f"quadftc export: {exc}", file=sys.stderr)
                return 2
    try:
        convert(d, data, summary, paths)
    except (KeyError, TypeError, ValueError) as exc:
        print(f"quadftc export: {d / 'summary.json'} lacks the flight's settings: {exc}", file=sys.stderr)
        return 2
    for what, path in paths.items():
        print(f"{what}: {path}")
    return 0


def convert(d: Path, data: Any, summary: dict[str, Any], paths: dict[str, Path]) -> None:
    """Write ``paths`` ("ulog", "mcap") from a flight directory's rows, summary and tlog (if any)."""
    texts: list[tuple[int, int, str]] = []
    params: list[tuple[str, float, bool]] = []
    t0_us = 0
    if (d / "plant.tlog").is_file():
        facts = read_tlog(d / "plant.tlog")
        texts = facts.texts
        params = [(n, v, i) for n, (v, i) in facts.params.items()]
        t0_us = 1000 * (facts.flight_t0_ms or 0)
    meta = meta_from_summary(summary, texts, params, t0_us)
    if "ulog" in paths:
        write_flight_ulog(paths["ulog"], data, meta)
    if "mcap" in paths:
        write_flight_mcap(paths["mcap"], data, meta)
