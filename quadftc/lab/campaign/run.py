"""Fly a campaign into its directory, resuming what an earlier run left, and write its summary and figures."""

from __future__ import annotations

import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from quadftc.lab.campaign.engines import run_dask, run_local
from quadftc.lab.campaign.results import RESULTS, Store
from quadftc.lab.campaign.spec import Spec, flight_flags, flight_table
from quadftc.lab.campaign.summary import write_summary
from quadftc.lab.campaign.tasks import GAMMA_FLAG, Task, make_tasks, run_task, task_scenarios
from quadftc.lab.campaign.ulogs import ULOG_DIR, write_campaign_ulogs
from quadftc.lab.progress_bar import CountBar
from quadlaws.registry import is_file_spec


def refuse_file_laws_on_dask(spec: Spec) -> None:
    """A law from a file flies with --engine local only: a Dask worker, on another machine, has not got the file
    (nor, if it had, would the code fingerprint that keeps its rows equal to ours cover it)."""
    files = [law for law in spec.laws if is_file_spec(law)]
    if files:
        raise RuntimeError(f"laws: {', '.join(files)} is a file, which Dask workers cannot import; allowed with "
                           "--engine dask: registered laws (a package with a quadftc.laws entry point, installed on "
                           "every worker); or run this spec with --engine local")


def run_campaign(spec: Spec, spec_text: str, out: Path, engine: str = "local", scheduler: str | None = None,
                 chunk: int = 256, progress: bool = True, ulog: bool = False) -> Path:
    if engine == "dask":
        refuse_file_laws_on_dask(spec)  # before anything is written or sent
    store = Store(out, spec)
    store.open(spec_text)
    cols = flight_table(spec)
    done = store.done_ids()
    todo = [i for i in range(spec.n_flights) if i not in done]
    tasks = make_tasks(spec, cols, todo, chunk)
    inputs = spec.column_names()
    bar = CountBar("campaign", initial=len(done)) if progress else None
    finished = len(done)

    def on_result(task: Task, verdict: dict[str, list[Any]]) -> None:
        if tuple(verdict["flight_id"]) != task.flight_ids:
            raise RuntimeError(f"a chunk came back with flights {verdict['flight_id'][:3]}... for "
                               f"{task.flight_ids[:3]}...")
        rows = {c: [cols[c][i] for i in task.flight_ids] for c in inputs}
        rows.update({c: v for c, v in verdict.items() if c != "flight_id"})
        store.write_part(rows)
        nonlocal finished
        finished += task.size
        if bar:
            bar(finished, spec.n_flights)

    try:
        if engine == "dask":
            if not scheduler:
                raise RuntimeError("--engine dask needs --scheduler tcp://HOST:PORT")
            run_dask(tasks, on_result, scheduler, f"{spec.digest()}-{uuid.uuid4().hex[:8]}")
        else:
            run_local(tasks, on_result)
    finally:
        if bar:
            bar.close()
    path = store.finish()
    report(out)
    if ulog:
        _write_ulogs(spec, cols, out, progress)
    return path


def _write_ulogs(spec: Spec, cols: dict[str, list[Any]], out: Path, progress: bool) -> None:
    """After the rows (which they leave alone): each flight flown again in this process for its ULog."""
    have = len(list((out / ULOG_DIR).glob("*.ulg"))) if (out / ULOG_DIR).is_dir() else 0
    bar = CountBar("ulog", initial=have) if progress else None
    count = have

    def done(_i: int) -> None:
        nonlocal count
        count += 1
        if bar:
            bar(count, spec.n_flights)

    try:
        write_campaign_ulogs(spec, cols, out, on_done=done)
    finally:
        if bar:
            bar.close()


def report(out: Path) -> list[Path]:
    """summary.json, summary.md and the figures, from results.parquet alone."""
    from quadftc.lab.campaign.plots import plot_heatmaps, plot_survival_curves  # optional: matplotlib

    table = pq.read_table(Path(out) / RESULTS)
    doc = write_summary(table, Path(out))
    return [out / "summary.json", out / "summary.md", *plot_survival_curves(doc, out), *plot_heatmaps(doc, out)]


def calibrate(spec: Spec, cols: dict[str, list[Any]], vehicles: int = 32) -> dict[str, tuple[float, float]]:
    """Each law's speed on this machine, (vehicle-steps per second, seconds per chunk beyond the flying): two
    short batches of the first cell at no fault (the slow case: nothing crashes), 1 and 3 s long, so that
    the cost of a chunk (building its scenario, starting the kernel) is told apart from the flying."""
    out = {}
    for law in spec.laws:
        flags = flight_flags(spec, cols, cols["law"].index(law))
        flags.pop(GAMMA_FLAG)
        run_task(Task(law, {**flags, "duration": 0.1}, (0,), ({GAMMA_FLAG: 0.0},)))  # compile or load the kernel
        walls, steps = [], []
        for seconds in (1.0, 3.0):
            task = Task(law, {**flags, "duration": seconds}, tuple(range(vehicles)), ({GAMMA_FLAG: 0.0},) * vehicles)
            t0 = time.perf_counter()
            run_task(task)
            walls.append(time.perf_counter() - t0)
            sc = task_scenarios(task)[0]
            steps.append(vehicles * sc.n_steps * sc.timing.substeps)
        rate = (steps[1] - steps[0]) / max(walls[1] - walls[0], 1e-9)
        out[law] = (rate, max(0.0, walls[0] - steps[0] / rate))
    return out


def vehicle_steps(spec: Spec, cols: dict[str, list[Any]]) -> dict[str, float]:
    """Physics steps of each law's flights if none crashed (an upper bound on the work)."""
    dur = np.array(cols["duration"], dtype=float)
    rate = np.array(cols["physics_rate"], dtype=float)
    law = np.array(cols["law"])
    return {lw: float((dur[law == lw] * rate[law == lw]).sum()) for lw in spec.laws}
