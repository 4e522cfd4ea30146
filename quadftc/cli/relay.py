"""``quadftc relay``: the seeded lossy UDP relay (``quadftc.ground.relay``) as a command."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import signal
import sys
from dataclasses import asdict
from pathlib import Path

from quadftc.ground.relay import LinkFaults, Relay, RelayConfig, RelayStats

DESCRIPTION = (
    "A seeded lossy UDP relay for the plant-companion link. The plant sends to --listen "
    "(sitl_plant --companion udpout:127.0.0.1:LISTEN_PORT); the relay forwards to --to, where the companion listens "
    "(companion --connect udpin:127.0.0.1:TO_PORT), and sends the companion's answers back to the address the "
    "plant's datagrams came from. Each direction drops, duplicates, delays and reorders datagrams at the given "
    "rates; a rate is one value for both directions or two, 'P2C,C2P' (plant->companion, companion->plant). The "
    "fate of the n-th datagram of a direction depends only on --seed, the direction and n, so a run is "
    "reproducible for the same datagram sequence. Runs until --duration, --max-datagrams, SIGINT or SIGTERM, then "
    "prints the counts per direction. Exit status: 0, or 2 for a bad flag (the reason on one line)."
)

PAIR_HELP = "one value for both directions, or P2C,C2P"


class UsageError(Exception):
    pass


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", default="127.0.0.1:14540", metavar="HOST:PORT",
                   help="where the plant sends (PX4's offboard port); port 0 picks a free one")
    p.add_argument("--to", default="127.0.0.1:14541", metavar="HOST:PORT", help="where the companion listens")
    p.add_argument("--drop", default="0", metavar="P[,P]", help=f"drop probability per datagram; {PAIR_HELP}")
    p.add_argument("--duplicate", default="0", metavar="P[,P]",
                   help=f"probability that a forwarded datagram is sent twice; {PAIR_HELP}")
    p.add_argument("--reorder", default="0", metavar="P[,P]",
                   help=f"probability that a datagram is held back behind the next one; {PAIR_HELP}")
    p.add_argument("--delay-ms", default="0", metavar="LO-HI[,LO-HI]",
                   help=f"latency drawn uniformly in [LO, HI] ms (a single number: fixed); FIFO; {PAIR_HELP}")
    p.add_argument("--reorder-hold-ms", default="100", metavar="MS",
                   help="longest a held-back datagram waits for one to overtake it, then it goes in order")
    p.add_argument("--seed", default="0", metavar="N", help="random seed, an integer in [0, 2^64)")
    # "%(default).0s" prints nothing: it only tells the defaults formatter not to append "(default: None)"
    p.add_argument("--duration", default=None, metavar="S",
                   help="stop after S wall seconds (default: never)%(default).0s")
    p.add_argument("--max-datagrams", default=None, metavar="N",
                   help="stop after N datagrams received, both directions (default: no limit)%(default).0s")
    p.add_argument("--max-pending", default="4096", metavar="N",
                   help="at most N datagrams delayed or held at once; more are dropped (counted as overflow)")
    p.add_argument("--stats", default=None, metavar="PATH", type=Path,
                   help="write the counts as JSON at exit%(default).0s")
    p.add_argument("--quiet", action="store_true", help="no start line on stderr, no table on stdout%(default).0s")


def _address(flag: str, text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"{flag} {text!r} is not HOST:PORT with a port in [0, 65535]")
    return host, int(port)


def _number(flag: str, text: str, lo: float, hi: float, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and lo <= v <= hi):
        raise UsageError(f"{flag} {text!r} is out of range; allowed: {what}")
    return v


def _pair(flag: str, text: str) -> tuple[str, str]:
    parts = text.split(",")
    if len(parts) == 1:
        return parts[0], parts[0]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise UsageError(f"{flag} {text!r} has {len(parts)} values; allowed: {PAIR_HELP}")


def _rates(flag: str, text: str) -> tuple[float, float]:
    a, b = _pair(flag, text)
    what = f"a probability in [0, 1] ({PAIR_HELP})"
    return _number(flag, a, 0.0, 1.0, what), _number(flag, b, 0.0, 1.0, what)


def _delay(flag: str, text: str) -> tuple[float, float]:
    what = f"milliseconds in [0, 10000] as LO-HI with LO <= HI, or one number ({PAIR_HELP})"
    lo_s, sep, hi_s = text.partition("-")
    lo = _number(flag, lo_s, 0.0, 10000.0, what) if lo_s else math.nan
    hi = _number(flag, hi_s, 0.0, 10000.0, what) if sep else lo
    if not (lo <= hi):
        raise UsageError(f"{flag} {text!r} is out of range; allowed: {what}")
    return lo, hi


def _integer(flag: str, text: str, lo: int, hi: int) -> int:
    if not text.strip().isdigit() or not lo <= int(text) <= hi:
        raise UsageError(f"{flag} {text!r} is not an integer in [{lo}, {hi}]")
    return int(text)


def config_from_args(a: argparse.Namespace) -> RelayConfig:
    drop = _rates("--drop", a.drop)
    dup = _rates("--duplicate", a.duplicate)
    reorder = _rates("--reorder", a.reorder)
    delays = [_delay("--delay-ms", t) for t in _pair("--delay-ms", a.delay_ms)]
    faults = [LinkFaults(drop=drop[i], duplicate=dup[i], reorder=reorder[i], delay_ms=delays[i]) for i in (0, 1)]
    return RelayConfig(
        listen=_address("--listen", a.listen), to=_address("--to", a.to), p2c=faults[0], c2p=faults[1],
        seed=_integer("--seed", a.seed, 0, (1 << 64) - 1),
        duration_s=None if a.duration is None else _number("--duration", a.duration, 0.0, 1e7,
                                                            "seconds in [0, 1e7]"),
        max_datagrams=None if a.max_datagrams is None else _integer("--max-datagrams", a.max_datagrams, 1, 10**12),
        reorder_hold_ms=_number("--reorder-hold-ms", a.reorder_hold_ms, 0.0, 10000.0, "milliseconds in [0, 10000]"),
        max_pending=_integer("--max-pending", a.max_pending, 1, 10**7),
    )


async def _serve(cfg: RelayConfig, quiet: bool) -> RelayStats:
    relay = Relay(cfg)
    await relay.start()
    loop = asyncio.get_running_loop()
    for sig, name in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
        loop.add_signal_handler(sig, relay.stop, name)
    if not quiet:
        host, port = relay.listen_address  # type: ignore[misc]
        print(f"quadftc relay: listening on {host}:{port} (plant side), forwarding to {cfg.to[0]}:{cfg.to[1]} "
              f"(companion side), seed {cfg.seed}", file=sys.stderr, flush=True)
    try:
        return await relay.wait()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
    except UsageError as exc:
        print(f"quadftc relay: error: {exc}", file=sys.stderr)
        return 2
    try:
        stats = asyncio.run(_serve(cfg, args.quiet))
    except OSError as exc:
        print(f"quadftc relay: error: cannot bind {cfg.listen[0]}:{cfg.listen[1]} or reach "
              f"{cfg.to[0]}:{cfg.to[1]}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.stats is not None:
        args.stats.write_text(json.dumps({"config": _config_dict(cfg), **stats.as_dict()}, indent=1) + "\n")
    if not args.quiet:
        print(stats.table(), flush=True)
    return 0


def _config_dict(cfg: RelayConfig) -> dict:
    return asdict(cfg)
