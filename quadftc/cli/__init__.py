"""``quadftc``: one command, one subcommand per job. Each subcommand lives in its own module."""

from __future__ import annotations

import argparse
import importlib
import sys

from quadrotor.cli_parser import ArgumentParser
from quadrotor.cli_paths import PathError, check_output_dir, check_output_file

# name -> (module, one-line help). A module provides add_arguments(parser) and run(args) -> exit code.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("quadftc.cli.simulate", "fly one scenario in-process (no sockets): verdict, CSV, plots"),
    "sweep": ("quadftc.cli.sweep", "largest fault gamma each controller survives (batched)"),
    "campaign": ("quadftc.cli.campaign", "a fault campaign over any axes: Parquet rows, survival with intervals"),
    "report": ("quadftc.cli.report", "re-run the paper's experiments under each reading; markdown report"),
    "mission": ("quadftc.cli.mission", "upload, download or clear a mission over MAVLink"),
    "fly": ("quadftc.cli.fly", "fly one scenario through sitl_plant and companion (the real stack)"),
    "compare": ("quadftc.cli.compare", "CISMC vs PID through the real stack: verdicts, metrics, plots"),
    "demo": ("quadftc.cli.demo", "the main job: when the fault bites and what each law does, three comparisons"),
    "laws": ("quadftc.cli.laws", "the registered control laws: source, kind, output and gains schema"),
    "relay": ("quadftc.cli.relay", "a seeded lossy UDP relay (drop, duplicate, delay, reorder)"),
    "command": ("quadftc.cli.command", "send one MQTT command to a companion, signed with its --command-key"),
    "export": ("quadftc.cli.export", "a flight directory as a ULog (PX4's tools) or an MCAP (Foxglove)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only``, just that subcommand's module is imported (the others would cost start-up)."""
    parser = ArgumentParser(
        prog="quadftc",
        description="Fault-tolerant quadrotor control testbed: CISMC vs PID under a hard-over motor fault, after "
        "'Passive Fault Tolerant Control on Quadrotors Using a Robust Sliding Mode Control', in-process or through a "
        "MAVLink SITL stack. What the paper leaves open: docs/readings.md.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        p = sub.add_parser(name, help=help_text, description=getattr(module, "DESCRIPTION", help_text),
                           formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def check_outputs(args: argparse.Namespace) -> None:
    """Every output a subcommand names is checked before it runs (a flight must not end in a traceback because
    its directory cannot be written); defaults are checked where the subcommand resolves them."""
    if getattr(args, "out", None) is not None:
        check_output_dir("--out", args.out)
    if getattr(args, "stats", None) is not None:
        check_output_file("--stats", args.stats)
    if args.command == "simulate":
        for flag in ("ulog", "mcap"):
            if getattr(args, flag, None) is not None:
                check_output_file(f"--{flag}", getattr(args, flag))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        check_outputs(args)
    except PathError as exc:
        print(f"quadftc {args.command}: {exc}", file=sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
