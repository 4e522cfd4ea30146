"""What the plant says as it shuts down: each link's counts and the lockstep counters in its log, and, with
``--stats PATH``, the loop timing, counters, link statistics and storage failures as JSON."""

from __future__ import annotations

import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

from quadrotor.storage import describe

log = logging.getLogger("sitl_plant")


def report_at_exit(ap: Any) -> None:
    """``ap``: the sitl_plant.autopilot.Autopilot that is closing."""
    for lk in ap.links:
        st = lk.stats
        log.info("link %s: %d packets in, %d bad, %d rejected (unsigned or bad signature), %d packets out",
                 lk.name, st.rx_packets, st.rx_bad, st.rx_rejected_unsigned, st.tx_packets)
    c = ap.counters
    log.info("plant down: %d states sent, %d answers, %d resends, %d stale, %d unarmed, %d clamped",
             c.states_sent, c.answers, c.resends, c.stale_answers, c.unarmed_answers, c.clamped_values)
    d = ap.deadlines.as_dict()
    log.info("last mission's loop: state -> command latency p50 %s us, p99 %s us, max %s us; %d missed deadlines, "
             "%d late steps (real time)", d["latency_p50_us"], d["latency_p99_us"], d["latency_max_us"],
             d["missed_deadlines"], d["late_steps"])
    if ap.cfg.stats_path:
        stats = {"clock": ap.clock.name, "loop": d, "counters": asdict(c),
                 "overruns": ap.overruns, "loop_errors": ap.loop.errors,
                 "links": {lk.name: asdict(lk.stats) for lk in ap.links}}
        stats["storage_failures"] = ap.storage_failures
        try:
            Path(ap.cfg.stats_path).write_text(json.dumps(stats, indent=2) + "\n")
        except OSError as exc:  # the disk that failed the records may fail this too: the exit stays clean
            log.error("--stats %s cannot be written: %s", ap.cfg.stats_path, describe(exc))
