"""``quadftc campaign --ulog``: one ULog per flight, ``ulog/FLIGHT_ID.ulg`` in the campaign's directory.

The batch kernel keeps no rows (only each flight's verdict), so a flight's ULog comes from flying its scenario
again in-process with ``quadftc.lab.simulate``, whose flight is the row's bit for bit (the campaign's own tests
check that), and writing those rows with the lab's ULog export (``quadftc.lab.ulog_export``), as ``quadftc
simulate --ulog`` does. The rows are neither read nor changed here: a campaign's Parquet is the same with or
without ``--ulog``. A ULog is written to a temporary name and renamed into place, so a killed campaign leaves
whole files only, and a resumed one (or one asked for ``--ulog`` after the rows were flown) writes just the
missing ones.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from quadftc.lab.campaign.spec import Spec, build_scenario, flight_flags
from quadftc.lab.simulate import simulate
from quadftc.lab.ulog_export import meta_from_summary, write_flight_ulog

ULOG_DIR = "ulog"


def ulog_path(out: Path, flight_id: int) -> Path:
    """A flight's ULog, named by its row's key (``flight_id``)."""
    return Path(out) / ULOG_DIR / f"{flight_id:06d}.ulg"


def write_campaign_ulogs(spec: Spec, cols: dict[str, list[Any]], out: Path, ids: Iterable[int] | None = None,
                         on_done: Callable[[int], None] | None = None) -> list[Path]:
    """The ULog of each flight in ``ids`` (default every one) that has none yet; returns the paths written."""
    (Path(out) / ULOG_DIR).mkdir(parents=True, exist_ok=True)
    written = []
    for i in sorted(range(spec.n_flights) if ids is None else ids):
        path = ulog_path(out, i)
        if path.exists():
            continue
        result = simulate(build_scenario(cols["law"][i], flight_flags(spec, cols, i)))
        tmp = path.with_suffix(".ulg.tmp")
        write_flight_ulog(tmp, result.data, meta_from_summary(result.summary))
        os.replace(tmp, path)
        written.append(path)
        if on_done:
            on_done(i)
    return written
