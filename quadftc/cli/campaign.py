"""``quadftc campaign``: a fault campaign over any scenario axis, rows in Parquet, resumable, on this machine's
cores or on a Dask cluster; ``quadftc campaign report DIR`` rebuilds the summary and figures."""

from __future__ import annotations

import argparse
import importlib.util
import signal
import sys
import time
from pathlib import Path
from types import FrameType

from quadftc.lab.campaign.engines import ENGINES
from quadftc.lab.campaign.spec import Spec, SpecError, check_scenarios, flight_table, load_spec
from quadftc.lab.campaign.tasks import make_tasks

DESCRIPTION = ("Fly a fault campaign: every combination of the spec's laws and axes (any simulate flag by its long "
               "name; grids, lists, seeds and uniform draws), chunks of the batched model on every core (--engine "
               "local) or on a Dask cluster (--engine dask). One Parquet row per flight in --out; the same command "
               "again resumes an interrupted campaign. 'quadftc campaign report DIR' rebuilds summary.json, "
               "summary.md and the figures from the Parquet alone. See docs/campaigns.md.")


class StoppedBySignal(BaseException):
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.yaml", help="the campaign spec (or 'report')")
    p.add_argument("dir", nargs="?", metavar="DIR", help="with 'report': the campaign directory")
    p.add_argument("--out", default=None, help="directory for the rows, summary and figures "
                   "(default flights/campaigns/<spec name>)")
    p.add_argument("--dry-run", action="store_true", help="print the flight count and a time estimate; fly nothing")
    p.add_argument("--engine", default="local", choices=ENGINES, help="where the chunks run")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address for --engine dask, tcp://HOST:8786")
    p.add_argument("--chunk", type=int, default=256, help="vehicles per task (one batch-kernel call)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--ulog", action="store_true", help="also write each flight as a ULog, DIR/ulog/FLIGHT_ID.ulg "
                   "(each flown again in this process for its rows; docs/records.md)")


def _fail(msg: str) -> int:
    print(f"quadftc campaign: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    missing = [m for m in ("pyarrow", "tqdm", "yaml") if importlib.util.find_spec(m) is None]
    if missing:
        return _fail(f"needs {', '.join(missing)}: pip install 'quadftc[campaign]'")
    if args.spec == "report":
        return _report(args)
    if args.dir is not None:
        return _fail(f"unexpected argument {args.dir!r}; allowed: SPEC.yaml, or 'report DIR'")
    if args.chunk < 1:
        return _fail(f"--chunk {args.chunk}: allowed a whole number >= 1")
    if args.engine == "dask" and not args.scheduler:
        return _fail("--engine dask needs --scheduler tcp://HOST:PORT")

    path = Path(args.spec)
    try:
        spec = load_spec(path)
        check_scenarios(spec)
    except SpecError as exc:
        return _fail(f"{path}: {exc}" if not str(exc).startswith(str(path)) else str(exc))
    out = Path(args.out) if args.out else Path("flights") / "campaigns" / path.stem
    if args.dry_run:
        return _dry_run(spec, out)
    from quadftc.lab.campaign.run import run_campaign  # optional: pyarrow (checked above)

    def stop(signum: int, _frame: FrameType | None) -> None:
        raise StoppedBySignal(signum)

    old = signal.signal(signal.SIGTERM, stop)
    t0 = time.perf_counter()
    try:
        results = run_campaign(spec, path.read_text(), out, engine=args.engine, scheduler=args.scheduler,
                               chunk=args.chunk, progress=not args.no_progress, ulog=args.ulog)
    except SpecError as exc:
        return _fail(str(exc))
    except RuntimeError as exc:
        return _fail(str(exc))
    except (KeyboardInterrupt, StoppedBySignal) as exc:
        name = exc.args[0] if isinstance(exc, StoppedBySignal) else "SIGINT"
        print(f"quadftc campaign: stopped by {name}; the finished chunks are in {out / 'parts'}: the same command "
              "again flies only the rest", file=sys.stderr)
        return 128 + (exc.signum if isinstance(exc, StoppedBySignal) else signal.SIGINT)
    finally:
        signal.signal(signal.SIGTERM, old)
    wall = time.perf_counter() - t0
    print(f"{spec.n_flights} flights in {wall:.1f} s ({args.engine}); written: {results}, "
          f"{out / 'summary.json'}, {out / 'summary.md'} and the figures in {out}"
          + (f"; a ULog per flight in {out / 'ulog'}" if args.ulog else ""))
    return 0


def _dry_run(spec: object, out: Path) -> int:
    from quadftc.lab.campaign.run import calibrate, vehicle_steps  # optional: pyarrow (checked above)

    assert isinstance(spec, Spec)
    cols = flight_table(spec)
    tasks = make_tasks(spec, cols, range(spec.n_flights), 256)
    steps = vehicle_steps(spec, cols)
    speed = calibrate(spec, cols)
    chunks = {law: sum(t.law == law for t in tasks) for law in spec.laws}
    est = sum(steps[law] / speed[law][0] + chunks[law] * speed[law][1] for law in spec.laws)
    shape = " x ".join([f"{len(spec.laws)} laws", *(f"{len(a.values)} {a.name}" for a in spec.grid_axes),
                        *([f"{spec.samples} samples"] if spec.samples > 1 else [])])
    print(f"{spec.n_flights} flights ({shape}); {spec.n_cells} cells; {len(tasks)} chunks of at most 256")
    print(f"{sum(steps.values()):.4g} vehicle-steps if none crashed; this machine: "
          + ", ".join(f"{law} {speed[law][0] / 1e6:.2f} M vehicle-steps/s + {speed[law][1] * 1e3:.0f} ms a chunk"
                      for law in spec.laws))
    print(f"estimate with --engine local: at most {est:.0f} s ({est / 60:.1f} min; flights that crash end sooner)")
    print(f"would write to {out}")
    return 0


def _report(args: argparse.Namespace) -> int:
    if not args.dir:
        return _fail("report needs the campaign directory: quadftc campaign report DIR")
    out = Path(args.dir)
    if not (out / "results.parquet").is_file():
        return _fail(f"{out}: no results.parquet (a campaign not finished yet, or not a campaign directory)")
    from quadftc.lab.campaign.run import report  # optional: pyarrow (checked above)

    try:
        paths = report(out)
    except SpecError as exc:
        return _fail(f"{out / 'results.parquet'}: {exc}")
    print("written: " + ", ".join(str(p) for p in paths))
    return 0
